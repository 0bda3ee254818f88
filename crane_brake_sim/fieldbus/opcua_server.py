"""The OPC UA server of the gateway (asyncua), in a thread of its own with its own loop.

The address space is the I/O map: ``Objects/Crane/<group>/<signal>`` (one folder per group of
the map), each a variable with its DataType (Boolean, Int16/UInt16/Int32/UInt32 for counts
and states, Double for scaled values in engineering units), and the properties
EngineeringUnits (the UNECE code where there is one) and EURange. The outputs
(``Crane/Commands``) are writable; a write goes to the gateway, which refuses a value out of
range (``BadOutOfRange``, nothing changes). A read of an input is answered from the gateway's
input image at once (a value callback: nothing is copied into the address space for it). The
variables a client monitors (a subscription's monitored items) are written into the address
space, where they changed, only while they are monitored and at the publishing interval the
client asked for (at most every :data:`REFRESH_S`), so the monitored items deliver the
changes at the intervals the client asks for; with nothing monitored the server's thread does
nothing between requests (it shares the GIL with the simulation thread).

Security: on a localhost endpoint anonymous access without security is offered (a test
bench on one machine); on any other host, or with ``opcua.security`` = ``basic256sha256``
on any host, only Basic256Sha256 (sign and encrypt) with the server certificate
``opcua.certificate`` / ``opcua.private_key``, and a user (``opcua.user`` /
``opcua.password``) or a client certificate from ``opcua.trusted_certificates``: anonymous
access is not offered there.

An OPC UA session that goes away without a word is found by the heartbeat watchdog
(``opcua.watchdog_ms``).
"""
from __future__ import annotations

import asyncio
import threading
import time
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

from asyncua import Server, ua
from asyncua.crypto.permission_rules import User, UserRole

from crane_brake_sim.fieldbus.gateway import FieldbusGateway, GatewayError
from crane_brake_sim.fieldbus.io_map import Signal

IFACE = "opcua"
NAMESPACE = "urn:crane_brake_sim:fieldbus"
REFRESH_S = 0.005            # monitored inputs: written at most this often
START_TIMEOUT_S = 60.0
LOCAL_HOSTS = {"localhost", "127.0.0.1", "::1", "[::1]"}
#: opcua.security: auto (none on localhost, Basic256Sha256 elsewhere), or Basic256Sha256
#: everywhere (e.g. to commission the secure endpoint on one machine)
SECURITY_MODES = ("auto", "basic256sha256")
_VARIANT = {"bool": ua.VariantType.Boolean, "int16": ua.VariantType.Int16,
            "uint16": ua.VariantType.UInt16, "int32": ua.VariantType.Int32,
            "uint32": ua.VariantType.UInt32}
#: UNECE common codes (OPC UA Part 8 EUInformation, namespace http://www.opcfoundation.org/UA/units/un/cefact)
_UNECE = {"rpm": ("RPM", "revolutions per minute"), "N": ("NEW", "newton"),
          "mm": ("MMT", "millimetre"), "ms": ("C26", "millisecond")}


def is_double(sig: Signal) -> bool:
    return sig.type != "bool" and sig.scale != 1


def engineering(sig: Signal, raw: int):
    if sig.type == "bool":
        return bool(raw)
    return float(sig.value_of(raw)) if is_double(sig) else int(raw)


def _eu(unit: str) -> ua.EUInformation:
    code, text = _UNECE.get(unit, ("", unit))
    unit_id = 0
    for ch in code:   # Part 8: UnitId from the common code, one byte per character
        unit_id = (unit_id << 8) | ord(ch)
    return ua.EUInformation(NamespaceUri="http://www.opcfoundation.org/UA/units/un/cefact",
                            UnitId=unit_id, DisplayName=ua.LocalizedText(unit),
                            Description=ua.LocalizedText(text))


class _Users:
    """opcua.user / opcua.password, or a trusted client certificate."""

    def __init__(self, user: str, password: str, trusted: list[bytes], local: bool):
        self.user, self.password, self.trusted = user, password, trusted
        self.local = local

    def get_user(self, iserver, username=None, password=None, certificate=None):
        if self.local:   # localhost: anonymous reads and writes (a bench on one machine)
            return User(role=UserRole.User, name=username or "anonymous")
        if username is not None:
            if self.user and username == self.user and password == self.password:
                return User(role=UserRole.User, name=username)
            return None
        if certificate is not None and self.trusted:
            der = certificate if isinstance(certificate, bytes) else getattr(
                certificate, "public_bytes", lambda *_: b"")(_der_encoding())
            return User(role=UserRole.User, name="certificate") if der in self.trusted else None
        return None


def _der_encoding():
    from cryptography.hazmat.primitives.serialization import Encoding

    return Encoding.DER


class OpcUaGatewayServer:
    """The OPC UA server of a :class:`FieldbusGateway` (see the module docstring)."""

    def __init__(self, gateway: FieldbusGateway, *, endpoint: str, certificate: str = "",
                 private_key: str = "", user: str = "", password: str = "", trusted: str = "",
                 security: str = "auto", log):
        self.gateway = gateway
        self.endpoint = endpoint
        url = urlparse(endpoint)
        if url.scheme != "opc.tcp" or not url.hostname or not url.port:
            raise ValueError(f"opcua.endpoint = {endpoint!r}: must be "
                             "opc.tcp://HOST:PORT/PATH")
        if security not in SECURITY_MODES:
            raise ValueError(f"opcua.security = {security!r}: must be one of "
                             + ", ".join(SECURITY_MODES))
        # local: anonymous access without security (a localhost endpoint, security auto)
        self.local = url.hostname in LOCAL_HOSTS and security == "auto"
        if not self.local:
            why = (f"opcua.endpoint = {endpoint!r} is not localhost" if security == "auto"
                   else f"opcua.security = {security!r}")
            if not (certificate and private_key):
                raise ValueError(f"{why}: set opcua.certificate and opcua.private_key "
                                 "(Basic256Sha256; anonymous access is offered on localhost "
                                 "only)")
            if not ((user and password) or trusted):
                raise ValueError(f"{why}: set opcua.user and opcua.password, or "
                                 "opcua.trusted_certificates")
        self.certificate, self.private_key = certificate, private_key
        self.user, self.password, self.trusted = user, password, trusted
        self.log = log
        self.nodes: dict[str, Any] = {}          # signal name -> Node
        self._writable: dict[Any, Signal] = {}   # NodeId -> output signal
        self._shown: dict[str, Any] = {}
        self._inputs: dict[Any, Signal] = {}       # NodeId -> input signal
        self._monitored: dict[Any, set] = {}      # NodeId of an input -> its callback handles
        self._read_image = None                   # the image the cached read values are of
        self._read_values: dict[Any, Any] = {}
        self._wake: asyncio.Event | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: Server | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._stop: asyncio.Event | None = None
        self.refused = 0

    # ------------------------------------------------------------------ lifecycle
    def start(self, wait: bool = False) -> "OpcUaGatewayServer":
        """Start serving. asyncua takes seconds to build its standard address space, so by
        default this does not wait (the node's executor must spin meanwhile): the server
        logs when it is up, and a failure to listen as an error (and on status)."""
        self._thread = threading.Thread(target=self._main, name="fieldbus-opcua", daemon=True)
        self._thread.start()
        if wait:
            if not self._ready.wait(START_TIMEOUT_S):
                raise OSError(f"opcua: the server did not start within {START_TIMEOUT_S:g} s")
            if self._error is not None:
                raise self._error
        return self

    def _up(self) -> None:
        self._ready.set()
        self.log.info(f"opcua: serving the I/O map on {self.endpoint} ("
                      + ("anonymous, no security: localhost" if self.local else
                         "Basic256Sha256 sign and encrypt") + ")")

    def _main(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._serve())
        except BaseException as exc:  # noqa: BLE001 - reported by start()
            if not self._ready.is_set():
                self._error = exc if isinstance(exc, (OSError, ValueError)) else OSError(
                    f"opcua: cannot start the server on {self.endpoint}: {exc!r}")
                self.log.error(f"opcua: {self._error}")
                self._ready.set()
        finally:
            loop.close()

    async def _serve(self) -> None:
        self._stop = asyncio.Event()
        self._wake = asyncio.Event()
        server = Server(user_manager=_Users(self.user, self.password,
                                            self._trusted_certificates(), self.local))
        await server.init()
        server.set_endpoint(self.endpoint)
        server.set_server_name("crane_brake_sim fieldbus gateway")
        if self.local:
            server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
            server.set_identity_tokens([ua.AnonymousIdentityToken])
        else:
            await server.load_certificate(self.certificate)
            await server.load_private_key(self.private_key)
            server.set_security_policy([ua.SecurityPolicyType.Basic256Sha256_SignAndEncrypt])
            tokens = [ua.UserNameIdentityToken] if self.user else []
            if self.trusted:
                tokens.append(ua.X509IdentityToken)
            server.set_identity_tokens(tokens)
        idx = await server.register_namespace(NAMESPACE)
        await self._build(server, idx)
        self._guard_writes(server)
        self._track_monitoring(server)
        self._server = server
        try:
            async with server:
                self._up()
                while not self._stop.is_set():
                    interval = None      # nothing monitored: wait for a monitored item
                    if self._monitored:
                        await self._refresh()
                        interval = self._refresh_interval_s()
                    self._wake.clear()
                    try:
                        await asyncio.wait_for(self._wake.wait(), interval)
                    except asyncio.TimeoutError:
                        pass
        except OSError as exc:
            raise OSError(f"opcua.endpoint = {self.endpoint!r}: cannot listen: "
                          f"{exc.strerror or exc}") from None

    def _trusted_certificates(self) -> list[bytes]:
        if not self.trusted:
            return []
        return [p.read_bytes() for p in sorted(Path(self.trusted).glob("*.der"))]

    async def _build(self, server: Server, idx: int) -> None:
        crane = await server.nodes.objects.add_folder(ua.NodeId("Crane", idx), "Crane")
        folders: dict[str, Any] = {}
        raw = self.gateway.inputs.raw
        for sig in self.gateway.signals:
            folder = folders.get(sig.group)
            if folder is None:
                folder = folders[sig.group] = await crane.add_folder(
                    ua.NodeId(f"Crane/{sig.group}", idx), sig.group)
            if sig.direction == "in":
                value = engineering(sig, raw[sig.name])
            else:
                value = engineering(sig, sig.raw_of(self.gateway.outputs[sig.name]))
            vtype = ua.VariantType.Double if is_double(sig) else _VARIANT[sig.type]
            node = await folder.add_variable(ua.NodeId(sig.opcua_path, idx), sig.name,
                                             ua.Variant(value, vtype))
            await node.write_attribute(ua.AttributeIds.Description, ua.DataValue(
                ua.Variant(ua.LocalizedText(sig.description), ua.VariantType.LocalizedText)))
            if sig.type != "bool":
                await node.add_property(0, "EURange", ua.Range(Low=float(sig.low),
                                                               High=float(sig.high)))
                await node.add_property(0, "EngineeringUnits", _eu(sig.unit))
            if sig.writable:
                await node.set_writable()
                self._writable[node.nodeid] = sig
            if sig.direction == "in":
                self._inputs[node.nodeid] = sig
                server.set_attribute_value_callback(node.nodeid, self._read_input)
            self.nodes[sig.name] = node
            self._shown[sig.name] = value

    def _guard_writes(self, server: Server) -> None:
        """Client writes to the outputs go to the gateway first; a refused one is
        BadOutOfRange and is not stored."""
        aspace = server.iserver.aspace
        plain = aspace.write_attribute_value
        gateway = self.gateway

        async def guarded(nodeid, attr, value):
            received = time.monotonic_ns()    # (the request decoded: its receipt instant)
            sig = self._writable.get(nodeid)
            if sig is not None and attr == ua.AttributeIds.Value and value.Value is not None:
                v = value.Value.Value
                try:
                    gateway.write(IFACE, IFACE, {sig.name: (bool(v) if sig.type == "bool"
                                                            else float(v))}, received)
                except (GatewayError, TypeError, ValueError) as exc:
                    self.refused += 1
                    self.log.warning(f"opcua: write refused: {exc}")
                    return ua.StatusCode(ua.StatusCodes.BadOutOfRange)
            return await plain(nodeid, attr, value)
        aspace.write_attribute_value = guarded

    def _read_input(self, nodeid, attr=ua.AttributeIds.Value) -> ua.DataValue:
        """An input's value as a read shows it: from the latest image (built on demand)."""
        image = self.gateway.inputs
        if image is not self._read_image:
            self._read_image, self._read_values = image, {}
        dv = self._read_values.get(nodeid)
        if dv is None:
            sig = self._inputs[nodeid]
            vtype = ua.VariantType.Double if is_double(sig) else _VARIANT[sig.type]
            dv = self._read_values[nodeid] = ua.DataValue(
                ua.Variant(engineering(sig, image.raw[sig.name]), vtype))
        return dv

    def _track_monitoring(self, server: Server) -> None:
        """Note which inputs are monitored (the address space's data-change callbacks: a
        monitored item registers one, deleting it removes it) and wake the refresh."""
        aspace = server.iserver.aspace
        add, delete = aspace.add_datachange_callback, aspace.delete_datachange_callback
        handles: dict[int, Any] = {}

        def added(nodeid, attr, callback):
            result = add(nodeid, attr, callback)
            code, handle = result
            if nodeid in self._inputs and attr == ua.AttributeIds.Value and code.is_good():
                self._monitored.setdefault(nodeid, set()).add(handle)
                handles[handle] = nodeid
                self._shown.pop(self._inputs[nodeid].name, None)   # its first value: now
                if self._wake is not None:
                    self._wake.set()
            return result

        def deleted(handle):
            delete(handle)
            nodeid = handles.pop(handle, None)
            if nodeid is not None:
                left = self._monitored.get(nodeid, set())
                left.discard(handle)
                if not left:
                    self._monitored.pop(nodeid, None)
        aspace.add_datachange_callback = added
        aspace.delete_datachange_callback = deleted

    def _refresh_interval_s(self) -> float:
        """The shortest publishing interval of the subscriptions (at least REFRESH_S)."""
        subs = getattr(getattr(self._server.iserver, "subscription_service", None),
                       "subscriptions", {})
        ms = [float(getattr(getattr(sub, "data", None), "RevisedPublishingInterval", 0) or 0)
              for sub in list(subs.values())]
        ms = [m for m in ms if m > 0]
        return max(REFRESH_S, min(ms) / 1e3) if ms else REFRESH_S

    async def _refresh(self) -> None:
        """The monitored inputs that changed into the address space (their monitored items
        see the change); a read keeps being answered from the image."""
        image = self.gateway.inputs
        raw = image.raw
        server = self._server
        for nodeid in list(self._monitored):
            sig = self._inputs[nodeid]
            value = engineering(sig, raw[sig.name])
            if sig.name in self._shown and value == self._shown[sig.name]:
                continue
            self._shown[sig.name] = value
            vtype = ua.VariantType.Double if is_double(sig) else _VARIANT[sig.type]
            await server.write_attribute_value(nodeid, ua.DataValue(ua.Variant(value, vtype)))
            # (the write replaced the value callback with the value written: reads go on
            # being answered from the image)
            server.set_attribute_value_callback(nodeid, self._read_input)

    def close(self) -> None:
        loop = self._loop
        if loop is None or loop.is_closed() or self._stop is None:
            return
        def stop():
            self._stop.set()
            if self._wake is not None:
                self._wake.set()
        try:
            loop.call_soon_threadsafe(stop)
        except RuntimeError:
            return
        if self._thread is not None:
            self._thread.join(timeout=15.0)

    def status(self) -> dict[str, Any]:
        out = {"fieldbus.opcua_endpoint": self.endpoint,
               "fieldbus.opcua_up": self._ready.is_set() and self._error is None,
               "fieldbus.opcua_refused_writes": self.refused}
        if self._error is not None:
            out["fieldbus.opcua_error"] = str(self._error)
        return out
