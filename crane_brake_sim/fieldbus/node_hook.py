"""The fieldbus gateways in brake_sim_node: their node parameters and their start-up.

The node declares :data:`FIELDBUS_PARAMETERS` (all read-only: set at start-up) and calls
:func:`start_gateways` once its simulation loop runs. With ``modbus.enabled`` and
``opcua.enabled`` both false (the default) it returns None at once and nothing of the
gateway runs: pymodbus and asyncua are imported only by an enabled server.
"""
from __future__ import annotations

import types
from typing import Any

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)

from crane_brake_sim.fieldbus.io_map import OWNERSHIP

_B, _I, _D, _S = (ParameterType.PARAMETER_BOOL, ParameterType.PARAMETER_INTEGER,
                  ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_STRING)
DEFAULT_MODBUS_PORT = 1502          # 502 is privileged; 1502 is the usual stand-in
DEFAULT_OPCUA_ENDPOINT = "opc.tcp://127.0.0.1:4840/crane_brake_sim/"


def _d(kind, text: str, **kw) -> ParameterDescriptor:
    return ParameterDescriptor(type=kind, read_only=True, description=text, **kw)


def _irange(lo: int, hi: int) -> dict:
    return {"integer_range": [IntegerRange(from_value=lo, to_value=hi, step=1)]}


def _frange(lo: float, hi: float) -> dict:
    return {"floating_point_range": [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]}


FIELDBUS_PARAMETERS: dict[str, tuple[Any, ParameterDescriptor]] = {
    "modbus.enabled": (False, _d(_B, "serve the I/O map over Modbus/TCP (docs/fieldbus.md)")),
    "modbus.port": (DEFAULT_MODBUS_PORT, _d(_I, "Modbus/TCP port (0: any free port, shown on "
                                                    "status)", **_irange(0, 65535))),
    "modbus.bind": ("127.0.0.1", _d(_S, "address the Modbus/TCP server binds to "
                                        "(0.0.0.0: every interface)")),
    "modbus.unit_id": (1, _d(_I, "the unit (device) id the server answers; others get "
                                 "exception 0B", **_irange(0, 255))),
    "modbus.watchdog_ms": (100.0, _d(_D, "the heartbeat unchanged this long (node clock), or "
                                         "the controller's connection closed: stop "
                                         "(fieldbus_watchdog)", **_frange(1.0, 60000.0))),
    "modbus.word_order": ("big", _d(_S, "32-bit values: big = high word first (lower "
                                        "address), little = low word first",
                                    additional_constraints="one of big, little")),
    "modbus.max_connections": (4, _d(_I, "connections served at once; more are closed at "
                                         "once", **_irange(1, 64))),
    "opcua.enabled": (False, _d(_B, "serve the I/O map as an OPC UA address space")),
    "opcua.endpoint": (DEFAULT_OPCUA_ENDPOINT, _d(_S, "OPC UA endpoint URL; a host other than "
                                                      "localhost needs Basic256Sha256 with "
                                                      "opcua.user/password or a certificate")),
    "opcua.security": ("auto", _d(_S, "auto: anonymous without security on a localhost "
                                      "endpoint, Basic256Sha256 elsewhere; basic256sha256: "
                                      "Basic256Sha256 only, on any host",
                                  additional_constraints="one of auto, basic256sha256")),
    "opcua.watchdog_ms": (100.0, _d(_D, "as modbus.watchdog_ms, for an OPC UA controller",
                                    **_frange(1.0, 60000.0))),
    "opcua.certificate": ("", _d(_S, "server certificate (DER/PEM) for Basic256Sha256")),
    "opcua.private_key": ("", _d(_S, "the certificate's private key (PEM)")),
    "opcua.user": ("", _d(_S, "user name accepted over Basic256Sha256 (with opcua.password)")),
    "opcua.password": ("", _d(_S, "password of opcua.user")),
    "opcua.trusted_certificates": ("", _d(_S, "directory of client certificates accepted "
                                              "instead of a user name (DER)")),
    "fieldbus.owns": ("stop", _d(_S, "outputs the controller drives: stop (the stop channel "
                                     "only), stop,brakes or stop,brakes,drive; the others "
                                     "keep the ROS interface's behaviour",
                                 additional_constraints="one of " + ", ".join(OWNERSHIP))),
    "fieldbus.server_process": (True, _d(_B, "run the Modbus/OPC UA servers in a process of "
                                             "their own (their request handling then takes "
                                             "no GIL time from the simulation thread)")),
    "fieldbus.feedback_delay_ms": (20.0, _d(_D, "brake feedback contacts switch this long "
                                                "after the armature", **_frange(0.0, 10000.0))),
}


def _param(node, name: str):
    return node.get_parameter(name).value


class GatewayHandle:
    """The running gateway and its servers (closed with the node)."""

    def __init__(self, gateway, servers):
        self.gateway = gateway
        self.servers = servers

    def status(self) -> dict[str, Any]:
        out = self.gateway.status()
        for server in self.servers:
            out.update(server.status())
        return out

    def close(self) -> None:
        for server in self.servers:
            server.close()
        self.servers = []


def request_reset(node, source: str) -> tuple[bool, str]:
    """The node's reset service, called for a controller's reset request."""
    response = types.SimpleNamespace(success=False, message="")
    node._on_reset_service(None, response)
    return bool(response.success), str(response.message)


def start_gateways(node, config) -> GatewayHandle | None:
    """Start the enabled servers on ``node`` (a running BrakeSimNode); None if none is
    enabled. ValueError (ConfigError-like, naming the parameter) on a bad setting."""
    modbus, opcua = bool(_param(node, "modbus.enabled")), bool(_param(node, "opcua.enabled"))
    if not (modbus or opcua):
        return None
    from crane_brake_sim.fieldbus.gateway import FieldbusGateway, GatewaySettings
    from crane_brake_sim.fieldbus.io_map import io_map

    brakes = tuple(b.name for b in config.brakes)
    signals = io_map(brakes)
    settings = GatewaySettings(
        owns=_param(node, "fieldbus.owns"),
        watchdog_ms={"modbus": float(_param(node, "modbus.watchdog_ms")),
                     "opcua": float(_param(node, "opcua.watchdog_ms"))},
        feedback_delay_ms=float(_param(node, "fieldbus.feedback_delay_ms")))
    log = node.get_logger()
    gateway = FieldbusGateway(signals, brakes, settings, submit=node.queue.put,
                              now_ns=node.clock.now_ns,
                              request_reset=lambda src: request_reset(node, src), log=log,
                              motor_speed_rpm=config.motor_speed_rpm,
                              wall_clock=node.clock.mode == "wall")
    node.loop.publisher.observers.append(gateway)
    # (the servers' process's writes wait in shared memory: they go in before any command)
    node.queue.feeders.append(gateway.drain_writes)
    modbus_kw = opcua_kw = None
    if modbus:
        modbus_kw = dict(host=_param(node, "modbus.bind"), port=int(_param(node, "modbus.port")),
                         unit_id=int(_param(node, "modbus.unit_id")),
                         word_order=_param(node, "modbus.word_order"),
                         max_connections=int(_param(node, "modbus.max_connections")))
    if opcua:
        opcua_kw = dict(endpoint=_param(node, "opcua.endpoint"),
                        certificate=_param(node, "opcua.certificate"),
                        private_key=_param(node, "opcua.private_key"),
                        user=_param(node, "opcua.user"), password=_param(node, "opcua.password"),
                        trusted=_param(node, "opcua.trusted_certificates"),
                        security=_param(node, "opcua.security"))
    servers = []
    try:
        if bool(_param(node, "fieldbus.server_process")):
            from crane_brake_sim.fieldbus.server_process import GatewayServerProcess

            servers.append(GatewayServerProcess(
                gateway, brakes, modbus=modbus_kw, opcua=opcua_kw, log=log,
                realtime_priority=int(node.get_parameter("realtime_priority").value),
                queue=node.queue).start())
        else:
            if modbus:
                from crane_brake_sim.fieldbus.modbus_server import ModbusGatewayServer

                servers.append(ModbusGatewayServer(gateway, log=log, **modbus_kw).start())
            if opcua:
                from crane_brake_sim.fieldbus.opcua_server import OpcUaGatewayServer

                servers.append(OpcUaGatewayServer(gateway, log=log, **opcua_kw).start())
    except BaseException:
        for server in servers:
            server.close()
        node.loop.publisher.observers.remove(gateway)
        node.queue.feeders.remove(gateway.drain_writes)
        raise
    return GatewayHandle(gateway, servers)
