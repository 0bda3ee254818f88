"""brake_sim_node with its OPC UA server, driven by asyncua's client, in lockstep."""
from __future__ import annotations

import asyncio
import socket

import pytest
from asyncua import Client, ua

from crane_brake_sim.fieldbus.io_map import io_map
from crane_brake_sim.fieldbus.opcua_server import NAMESPACE, engineering, is_double
from crane_brake_sim.recording.mcap_reader import read_run
from crane_brake_sim.testing import CraneSim
from crane_brake_sim.testing.harness import NodeProcess, reserve_domain
from fieldbus_checks import kill_servers_and_see_the_watchdog_stop

STEP_S = 0.005
SIGNALS = io_map()


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class UaClient:
    """asyncua's client on a loop of its own in this thread (the test is synchronous)."""

    def __init__(self, endpoint: str):
        self.loop = asyncio.new_event_loop()
        for _ in range(600):      # the server takes seconds to come up: try until it is
            self.client = Client(endpoint, timeout=60)
            try:
                self.run(self.client.connect())
                break
            except (OSError, asyncio.TimeoutError):
                self.run(asyncio.sleep(0.2))
        else:
            raise AssertionError(f"no OPC UA server at {endpoint}")
        self.idx = self.run(self.client.get_namespace_index(NAMESPACE))

    def run(self, coro):
        return self.loop.run_until_complete(coro)

    def node(self, sig):
        return self.client.get_node(ua.NodeId(sig.opcua_path, self.idx))

    def read(self, name: str):
        return self.run(self.node(_sig(name)).read_value())

    def write(self, name: str, value):
        sig = _sig(name)
        vtype = (ua.VariantType.Double if is_double(sig) else
                 {"bool": ua.VariantType.Boolean, "uint16": ua.VariantType.UInt16}[sig.type])
        return self.run(self.node(sig).write_value(ua.DataValue(ua.Variant(value, vtype))))

    def close(self):
        self.run(self.client.disconnect())
        self.loop.close()


def _sig(name):
    return next(s for s in SIGNALS if s.name == name)


def test_address_space_writes_subscriptions_and_a_stop(tmp_path):
    endpoint = f"opc.tcp://127.0.0.1:{_free_port()}/crane_brake_sim/"
    params = {"opcua.enabled": True, "opcua.endpoint": endpoint, "opcua.watchdog_ms": 1000.0,
              "fieldbus.owns": "stop,brakes,drive"}
    with CraneSim(tmp_path, params, step_s=STEP_S) as sim:
        sim.step()
        c = UaClient(endpoint)
        try:
            # every signal, with its data type, units and range
            for sig in SIGNALS:
                node = c.node(sig)
                vt = c.run(node.read_data_type_as_variant_type())
                want = (ua.VariantType.Double if is_double(sig) else
                        {"bool": ua.VariantType.Boolean, "int16": ua.VariantType.Int16,
                         "uint16": ua.VariantType.UInt16, "int32": ua.VariantType.Int32,
                         "uint32": ua.VariantType.UInt32}[sig.type])
                assert vt == want, sig.name
                if sig.type != "bool":
                    rng = c.run(c.run(node.get_child("0:EURange")).read_value())
                    assert (rng.Low, rng.High) == (sig.low, sig.high)
                    eu = c.run(c.run(node.get_child("0:EngineeringUnits")).read_value())
                    assert eu.DisplayName.Text == sig.unit
                c.run(node.read_value())
            # a subscription delivers the sample index as the steps go
            seen = []

            class Handler:
                def datachange_notification(self, node, val, data):
                    seen.append(val)
            sub = c.run(c.client.create_subscription(10, Handler()))
            c.run(sub.subscribe_data_change(c.node(_sig("sample_index"))))
            sim.run_for(0.05)
            for _ in range(6000):
                c.run(asyncio.sleep(0.01))
                if seen and seen[-1] == round(sim.time_s * 1000):
                    break
            assert seen and seen[-1] == round(sim.time_s * 1000), seen[-5:]
            assert c.read("motor_speed") == pytest.approx(712.0, abs=1.0)
            assert c.read("phase") == 0 and c.read("brake_1_lifted") is True
            # the take-over, a refused write, a set-point and the stop
            for name, value in (("stop_channel", True), ("drive_enable", True),
                                ("brake_1_release", True), ("brake_2_release", True),
                                ("speed_setpoint", 712.0), ("heartbeat", 1)):
                c.write(name, value)
            with pytest.raises(ua.UaStatusCodeError, match="BadOutOfRange"):
                c.write("speed_setpoint", 3500.0)
            assert c.read("speed_setpoint") == 712.0
            t_speed = sim.time_s
            c.write("speed_setpoint", 650.0)
            hb = 1
            for _ in range(10):
                sim.step()
                hb += 1
                c.write("heartbeat", hb)
            t_stop = sim.time_s
            c.write("stop_channel", False)
            assert sim.step_until(lambda s: s.phase == "held", max_s=10.0)
            rt = sim.status()["real-time"]
            assert rt["stop.source"] == "opcua"
            path = rt["mcap_file"]
        finally:
            c.close()
    rec = read_run(path)
    assert rec.stop_time_s == pytest.approx(t_stop, abs=1e-12)
    assert [(a["type"], a["source"], a["t_s"]) for a in rec.actions] == [
        ("SpeedCommand", "opcua", pytest.approx(t_speed, abs=1e-12))]


def test_a_remote_endpoint_needs_a_certificate_and_a_user(tmp_path):
    domain = reserve_domain()
    try:
        node = NodeProcess(tmp_path, domain.domain_id, {
            "opcua.enabled": True, "opcua.endpoint": "opc.tcp://0.0.0.0:48400/crane/"})
        rc = node.proc.wait(120)
        assert rc == 2, node.log()
        assert "opcua.certificate" in node.log()
        node.stop()
    finally:
        domain.release()


def _certificate(tmp_path, name: str, app_uri: str, usage) -> tuple[str, str]:
    """A self-signed application certificate (DER) and its key (PEM), as asyncua makes them."""
    from asyncua.crypto import cert_gen
    from cryptography import x509
    from cryptography.hazmat.primitives.serialization import Encoding

    key = cert_gen.generate_private_key()
    cert = cert_gen.generate_self_signed_app_certificate(
        key, name, {"organizationName": "crane_brake_sim tests"},
        [x509.UniformResourceIdentifier(app_uri), x509.DNSName("localhost")], extended=[usage])
    cert_path, key_path = tmp_path / f"{name}.der", tmp_path / f"{name}_key.pem"
    cert_path.write_bytes(cert.public_bytes(Encoding.DER))
    key_path.write_bytes(cert_gen.dump_private_key_as_pem(key))
    return str(cert_path), str(key_path)


def test_the_secure_endpoint_with_asyncuas_client_on_loopback(tmp_path):
    """opcua.security = basic256sha256 on 127.0.0.1: Basic256Sha256 sign and encrypt with
    a user is the only way in; such a client reads the inputs and takes the outputs over."""
    from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256
    from cryptography.x509.oid import ExtendedKeyUsageOID

    server_cert, server_key = _certificate(tmp_path, "server", "urn:crane_brake_sim:server",
                                           ExtendedKeyUsageOID.SERVER_AUTH)
    client_cert, client_key = _certificate(tmp_path, "client", "urn:crane_brake_sim:client",
                                           ExtendedKeyUsageOID.CLIENT_AUTH)
    endpoint = f"opc.tcp://127.0.0.1:{_free_port()}/crane_brake_sim/"
    params = {"opcua.enabled": True, "opcua.endpoint": endpoint,
              "opcua.security": "basic256sha256", "opcua.certificate": server_cert,
              "opcua.private_key": server_key, "opcua.user": "plc",
              "opcua.password": "s3cret", "opcua.watchdog_ms": 1000.0}
    loop = asyncio.new_event_loop()
    run = loop.run_until_complete

    def secure_client(user: str, password: str) -> Client:
        client = Client(endpoint, timeout=60)
        client.application_uri = "urn:crane_brake_sim:client"
        run(client.set_security(SecurityPolicyBasic256Sha256, client_cert, client_key,
                                server_certificate=server_cert,
                                mode=ua.MessageSecurityMode.SignAndEncrypt))
        client.set_user(user)
        client.set_password(password)
        return client

    with CraneSim(tmp_path / "node", params, step_s=STEP_S) as sim:
        sim.run_for(0.02)
        client = None
        for _ in range(600):      # the server takes seconds to come up
            client = secure_client("plc", "s3cret")
            try:
                run(client.connect())
                break
            except (OSError, asyncio.TimeoutError):
                run(asyncio.sleep(0.2))
        else:
            raise AssertionError(f"no OPC UA server at {endpoint}")
        try:
            # only the secure policy is offered, with a user name
            endpoints = run(client.get_endpoints())
            assert {e.SecurityPolicyUri for e in endpoints} == {
                SecurityPolicyBasic256Sha256.URI}
            assert {e.SecurityMode for e in endpoints} == {
                ua.MessageSecurityMode.SignAndEncrypt}
            idx = run(client.get_namespace_index(NAMESPACE))
            node = lambda p: client.get_node(ua.NodeId(p, idx))  # noqa: E731
            assert run(node("Crane/Link/sample_index").read_value()) == round(
                sim.time_s * 1000)
            run(node("Crane/Commands/stop_channel").write_value(
                ua.DataValue(ua.Variant(True, ua.VariantType.Boolean))))
            run(node("Crane/Commands/heartbeat").write_value(
                ua.DataValue(ua.Variant(1, ua.VariantType.UInt16))))
            sim.step()
            assert run(node("Crane/Link/outputs_owned").read_value()) is True
            # no way in without security, nor with a wrong password
            plain = Client(endpoint, timeout=60)   # (no endpoint without security)
            with pytest.raises(ua.UaError, match="No matching endpoints"):
                run(plain.connect())
            wrong = secure_client("plc", "guess")
            with pytest.raises(ua.uaerrors.BadUserAccessDenied):
                run(wrong.connect())
        finally:
            run(client.disconnect())
            loop.close()


def test_modbus_and_opc_ua_at_once_show_one_image(tmp_path):
    """Both servers enabled (one servers' process, one input image in shared memory): a
    Modbus read and an OPC UA read show the same sample; the process ending is the
    controller lost (a watchdog stop)."""
    from pymodbus.client import ModbusTcpClient

    from crane_brake_sim.fieldbus.registers import unpack

    endpoint = f"opc.tcp://127.0.0.1:{_free_port()}/crane_brake_sim/"
    params = {"opcua.enabled": True, "opcua.endpoint": endpoint, "modbus.enabled": True,
              "modbus.port": 0, "modbus.watchdog_ms": 60000.0, "opcua.watchdog_ms": 60000.0}
    with CraneSim(tmp_path, params, step_s=STEP_S) as sim:
        sim.step()
        rt = sim.status()["real-time"]
        pid = int(rt["fieldbus.server_pid"])
        assert pid != sim.node.proc.pid and rt["fieldbus.server_process"] == "running"
        host, port = rt["fieldbus.modbus_endpoint"].rsplit(":", 1)
        mb = ModbusTcpClient(host, port=int(port), timeout=30, retries=0)
        assert mb.connect()
        ua_client = UaClient(endpoint)
        index = _sig("sample_index")
        try:
            for _ in range(3):
                sim.step()
                regs = mb.read_input_registers(index.address, count=index.registers,
                                               device_id=1)
                assert not regs.isError(), regs
                assert unpack(index, regs.registers) == ua_client.read("sample_index") > 0
            assert not mb.write_coil(0, True, device_id=1).isError()       # stop channel 1
            assert not mb.write_register(0, 1, device_id=1).isError()      # the take-over
            sim.step()
            kill_servers_and_see_the_watchdog_stop(sim, pid, 120.0)
        finally:
            mb.close()
            try:
                ua_client.close()
            except Exception:  # noqa: BLE001 - its server is gone
                pass
        assert sim.node.alive
