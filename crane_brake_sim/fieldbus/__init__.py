"""Fieldbus gateways: a PLC as the controller under test, over Modbus/TCP or OPC UA.

:mod:`.io_map` is the one I/O map; :mod:`.gateway` the server-independent core (outputs,
watchdog, feedback contacts, commands into the simulation loop); :mod:`.modbus_server` and
:mod:`.opcua_server` the two servers (pymodbus and asyncua are imported only there, and only
when a server is enabled). See docs/fieldbus.md.
"""
