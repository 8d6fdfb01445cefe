"""absd's UDS server against a real tester: udsoncan on can-isotp's pure-Python ISO-TP stack
over python-can on vcan0, talking to `absd uds-serve` (the kernel's ISO-TP on absd's side).

The fault memory is written here in diag::store's file format (header with the body's length
and CRC-32, JSON body), with values chosen by hand; every expectation is worked out from those
values and docs/uds.md's encodings. Run in a guest with vcan0 and can-isotp:

    tests/with-vcan .venv/bin/python -m pytest -q tests/uds
"""

import json
import os
import pathlib
import subprocess
import time
import zlib

import pytest

can = pytest.importorskip("can")
isotp = pytest.importorskip("isotp")
udsoncan = pytest.importorskip("udsoncan")
from cryptography.hazmat.primitives.cmac import CMAC  # noqa: E402
from cryptography.hazmat.primitives.ciphers import algorithms  # noqa: E402
from udsoncan.client import Client  # noqa: E402
from udsoncan.connections import PythonIsoTpConnection  # noqa: E402
from udsoncan.exceptions import NegativeResponseException, TimeoutException  # noqa: E402
from udsoncan.services import (  # noqa: E402
    DiagnosticSessionControl,
    ECUReset,
    TesterPresent,
)

ROOT = pathlib.Path(__file__).resolve().parents[2]
ABSD = pathlib.Path(os.environ.get("ABSD_BIN", ROOT / "target" / "release" / "absd"))
IFACE = os.environ.get("ABSD_UDS_IFACE", "vcan0")
SECRET = bytes(range(0x10, 0x20))
NA = 0x7FFFFFFF
FL_LOST, FL_ERRATIC, DRIVER_LOST = 0x501187, 0x50112F, 0x503187
T0 = 1_766_000_000_000_000_000  # ns since the epoch, December 2025

if not pathlib.Path(f"/sys/class/net/{IFACE}").exists():
    pytest.skip(f"no {IFACE} (run through tests/with-vcan)", allow_module_level=True)


def version():
    for line in (ROOT / "Cargo.toml").read_text().splitlines():
        if line.startswith("version = "):
            return line.split('"')[1]
    raise AssertionError("no version in Cargo.toml")


def freeze(v_ref, wheels, slip, mu, cmd, driver, mode):
    return {"v_ref_mm_s": v_ref, "wheel_mm_s": wheels, "slip_e4": slip, "mu_e4": mu,
            "command_cbar": cmd, "driver_cbar": driver, "mode": mode}


FL_FRAME = freeze(22222, [15000, 22000, 22100, 21900], [3250, 100, 50, 150],
                  [7000, None, None, None], [4500, 9000, 9000, 9000], 9000, 1)


def write_memory(d: pathlib.Path):
    """FL lost confirmed (0xAF, 2 occurrences, 5 clean cycles), driver lost pending (0x27)."""
    body = {
        "operation_cycle": 7,
        "dtcs": [
            {"dtc": FL_LOST, "status": 0xAF, "debounce": 3, "clean_cycles": 5,
             "record": {"occurrences": 2, "first_failure_unix_ns": T0,
                        "last_failure_unix_ns": T0 + 5_000_000_000, "first_failure_cycle": 6,
                        "freeze_frame": FL_FRAME}},
            {"dtc": DRIVER_LOST, "status": 0x27, "debounce": 1, "clean_cycles": 0,
             "record": {"occurrences": 1, "first_failure_unix_ns": T0 + 1,
                        "last_failure_unix_ns": T0 + 1, "first_failure_cycle": 7,
                        "freeze_frame": freeze(None, [None] * 4, [None] * 4, [None] * 4,
                                               [None] * 4, None, 0)}},
        ],
    }
    b = json.dumps(body).encode()
    head = f"absd-fault-memory 1 {len(b)} {zlib.crc32(b):08x}\n".encode()
    (d / "faults.json").write_bytes(head + b + b"\n")


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    d = tmp_path_factory.mktemp("uds")
    state = d / "state"
    state.mkdir()
    write_memory(state)
    key = d / "uds.key"
    key.write_text(SECRET.hex() + "\n")
    key.chmod(0o600)
    cfg = d / "absd.toml"
    cfg.write_text(
        "[can]\niface = \"vcan0\"\n\n[uds]\nenabled = true\nphysical_request_id = 0x7E0\n"
        f"response_id = 0x7E8\nsecurity_key_file = \"{key}\"\n")
    p = subprocess.Popen([str(ABSD), "uds-serve", "--iface", IFACE, "--state-dir", str(state),
                          "--config", str(cfg)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True)
    line = p.stdout.readline()
    assert "serving" in line, line + (p.stdout.read() if p.poll() is not None else "")
    yield {"proc": p, "state": state, "digest": zlib.crc32(cfg.read_bytes()).to_bytes(4, "big")}
    p.terminate()
    out, _ = p.communicate(timeout=10)
    assert p.returncode == 0, out


class Digest(udsoncan.DidCodec):
    def encode(self, v):
        return v

    def decode(self, b):
        return bytes(b)

    def __len__(self):
        return 4


def algo(level, seed, params):
    c = CMAC(algorithms.AES128(params))
    c.update(bytes(seed))
    return c.finalize()


def client_config(timeout=5.0):
    c = dict(udsoncan.configs.default_client_config)
    c.update({
        "request_timeout": timeout,
        "p2_timeout": timeout,
        "p2_star_timeout": timeout,
        "security_algo": algo,
        "security_algo_params": SECRET,
        "data_identifiers": {
            0xF190: udsoncan.AsciiCodec(17),  # VIN: absd has none (NRC 0x31)
            0xF195: udsoncan.AsciiCodec(len(version())),
            0xF197: udsoncan.AsciiCodec(4),
            0xFD00: ">iiii", 0xFD01: ">i", 0xFD02: ">iiii", 0xFD03: ">iiii", 0xFD04: ">iiii",
            0xFD05: ">i", 0xFD06: "B", 0xFD07: ">Q", 0xFD08: ">QQQQQ", 0xFD10: Digest(),
        },
    })
    return c


class UdsTester:
    """A bus, a physical client (0x7E0 -> 0x7E8) and a functional one (0x7DF -> 0x7E8)."""

    def __init__(self, timeout=5.0):
        self.bus = can.Bus(interface="socketcan", channel=IFACE)
        self.timeout = timeout

    def client(self, txid=0x7E0, timeout=None):
        addr = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=txid, rxid=0x7E8)
        stack = isotp.CanStack(self.bus, address=addr, params={"blocking_send": False})
        return Client(PythonIsoTpConnection(stack), config=client_config(timeout or self.timeout))

    def close(self):
        self.bus.shutdown()


@pytest.fixture
def tester(server):
    t = UdsTester()
    yield t
    t.close()


def nrc(fn, *a, **kw):
    with pytest.raises(NegativeResponseException) as e:
        fn(*a, **kw)
    return e.value.response.code


def test_identification_and_live_data(server, tester):
    with tester.client() as c:
        r = c.read_data_by_identifier([0xF195, 0xF197, 0xFD10])
        v = r.service_data.values
        assert v[0xF195] == version()
        assert v[0xF197] == "absd"
        assert v[0xFD10] == server["digest"]
        # uds-serve has no control loop: every live value is "not available".
        r = c.read_data_by_identifier([0xFD00, 0xFD01, 0xFD05, 0xFD06, 0xFD07, 0xFD08])
        v = r.service_data.values
        assert v[0xFD00] == (NA, NA, NA, NA)
        assert v[0xFD01] == (NA,) and v[0xFD05] == (NA,)
        assert v[0xFD06] == (0xFF,)
        assert v[0xFD07] == (2**64 - 1,)
        assert v[0xFD08] == (2**64 - 1,) * 5
        assert nrc(c.read_data_by_identifier, [0xF190]) == 0x31


def test_read_dtcs_with_each_sub_function(server, tester):
    with tester.client() as c:
        r = c.get_number_of_dtc_by_status_mask(0x08)
        assert r.service_data.dtc_count == 1
        assert r.service_data.status_availability.get_byte_as_int() == 0xFF
        r = c.get_number_of_dtc_by_status_mask(0x01)
        assert r.service_data.dtc_count == 2
        r = c.get_dtc_by_status_mask(0x04)
        got = [(d.id, d.status.get_byte_as_int()) for d in r.service_data.dtcs]
        assert got == [(FL_LOST, 0xAF), (DRIVER_LOST, 0x27)]
        r = c.get_supported_dtc()
        assert len(r.service_data.dtcs) == 58
        assert r.service_data.dtcs[2].id == FL_ERRATIC
        assert r.service_data.dtcs[2].status.get_byte_as_int() == 0x50
        # The freeze frame: record 1 with the seven DIDs, the stored fixed point as sent.
        r = c.get_dtc_snapshot_by_dtc_number(FL_LOST, record_number=0x01)
        (dtc,) = r.service_data.dtcs
        assert dtc.id == FL_LOST and dtc.status.get_byte_as_int() == 0xAF
        snap = {s.did: s.data for s in dtc.snapshots}
        assert {s.record_number for s in dtc.snapshots} == {1}
        assert snap == {
            0xFD01: (22222,), 0xFD00: (15000, 22000, 22100, 21900),
            0xFD02: (3250, 100, 50, 150), 0xFD03: (7000, NA, NA, NA),
            0xFD04: (4500, 9000, 9000, 9000), 0xFD05: (9000,), 0xFD06: (1,),
        }
        # Extended data: occurrences (u32), aging (u8), first failure time (u64 ns).
        for rec, size, want in [(0x01, 4, 2), (0x02, 1, 5), (0x04, 4, 6), (0x05, 8, T0),
                                (0x06, 8, T0 + 5_000_000_000)]:
            r = c.get_dtc_extended_data_by_dtc_number(FL_LOST, record_number=rec, data_size=size)
            (dtc,) = r.service_data.dtcs
            (ext,) = dtc.extended_data
            assert ext.record_number == rec
            assert int.from_bytes(ext.raw_data, "big") == want, rec
        assert nrc(c.get_dtc_snapshot_by_dtc_number, FL_LOST, record_number=0x02) == 0x31
        assert nrc(c.get_dtc_snapshot_by_dtc_number, 0x123456, record_number=0x01) == 0x31


def test_negative_responses(server, tester):
    with tester.client() as c:
        assert nrc(c.change_session, DiagnosticSessionControl.Session.programmingSession) == 0x12
        assert nrc(c.control_dtc_setting, 0x01) == 0x7F          # default session
        assert nrc(c.ecu_reset, ECUReset.ResetType.hardReset) == 0x7E
        assert nrc(c.start_routine, 0xF001, b"\x00") == 0x7F       # RoutineControl: extended only
        assert nrc(c.request_seed, 1) == 0x7F
        assert nrc(c.clear_dtc, 0x123456) == 0x31
        bad = udsoncan.Request(TesterPresent, subfunction=0, data=b"\x00")
        with pytest.raises(NegativeResponseException) as e:
            c.send_request(bad)
        assert e.value.response.code == 0x13
        c.change_session(DiagnosticSessionControl.Session.extendedDiagnosticSession)
        assert nrc(c.send_key, 1, bytes(16)) == 0x24               # no seed requested
        assert nrc(c.control_dtc_setting, 0x02) == 0x33            # locked
        assert nrc(c.start_routine, 0x0200, b"\x00") == 0x31       # no such routine
        assert nrc(c.start_routine, 0xF001, b"\x00") == 0x33       # the actuator test: locked
        c.change_session(DiagnosticSessionControl.Session.defaultSession)


def test_functional_requests(server, tester):
    with tester.client(txid=0x7DF, timeout=1.0) as f:
        assert f.tester_present().positive
        r = f.read_data_by_identifier([0xF197])
        assert r.service_data.values[0xF197] == "absd"
        # An unsupported DID, functionally: NRC 0x31 is not sent.
        with pytest.raises(TimeoutException):
            f.read_data_by_identifier([0xF190])


def test_security_access_right_then_wrong(server, tester):
    with tester.client() as c:
        c.change_session(DiagnosticSessionControl.Session.extendedDiagnosticSession)
        c.unlock_security_access(1)
        # Unlocked: DTC setting off is allowed, and the seed is now zeros.
        assert c.control_dtc_setting(0x02).positive
        assert c.request_seed(1).service_data.seed == bytes(16)
        assert c.control_dtc_setting(0x01).positive
        # Unlocked, the actuator test is still refused: `absd uds-serve` has no control loop.
        assert nrc(c.start_routine, 0xF001, b"\x00") == 0x22
        # A new session locks again; three wrong keys, then the delay.
        c.change_session(DiagnosticSessionControl.Session.extendedDiagnosticSession)
        codes = []
        for _ in range(3):
            seed = c.request_seed(1).service_data.seed
            assert len(seed) == 16 and seed != bytes(16)
            codes.append(nrc(c.send_key, 1, bytes(16)))
        assert codes == [0x35, 0x35, 0x36]
        assert nrc(c.request_seed, 1) == 0x37
        c.change_session(DiagnosticSessionControl.Session.defaultSession)


def memory_file(state):
    b = (state / "faults.json").read_bytes()
    head, body = b.split(b"\n", 1)
    return json.loads(body)


def test_clear_then_reset_reads_the_stored_memory(server, tester):
    state = server["state"]
    with tester.client() as c:
        assert c.clear_dtc(DRIVER_LOST).positive
        r = c.get_dtc_by_status_mask(0x01)
        assert [d.id for d in r.service_data.dtcs] == [FL_LOST]
        stored = memory_file(state)
        assert [d["dtc"] for d in stored["dtcs"]] == [FL_LOST], "the clear was saved"
        assert stored["operation_cycle"] == 7
        assert c.clear_dtc(0xFFFFFF).positive
        assert c.get_number_of_dtc_by_status_mask(0xFF).service_data.dtc_count == 58
        assert c.get_number_of_dtc_by_status_mask(0x2F).service_data.dtc_count == 0
        # softReset: the server restarts and reads the memory from its file again.
        c.change_session(DiagnosticSessionControl.Session.extendedDiagnosticSession)
        assert c.ecu_reset(ECUReset.ResetType.softReset).positive
    deadline = time.monotonic() + 10
    line = ""
    while "restarted" not in line and time.monotonic() < deadline:
        line = server["proc"].stdout.readline()
    assert "restarted" in line
    assert "serving" in server["proc"].stdout.readline()
    with tester.client() as c:
        # Back in the default session (ControlDTCSetting is refused there), cleared memory.
        assert nrc(c.control_dtc_setting, 0x01) == 0x7F
        assert c.get_number_of_dtc_by_status_mask(0x2F).service_data.dtc_count == 0
        r = c.get_dtc_snapshot_by_dtc_number(FL_LOST, record_number=0x01)
        (dtc,) = r.service_data.dtcs
        assert dtc.status.get_byte_as_int() == 0x50 and dtc.snapshots == []
    assert memory_file(state)["dtcs"] == []
    # The three wrong keys of test_security_access_right_then_wrong outlive the restart: the
    # counter is kept in the file, and the 10 s delay runs again from the server's start.
    assert memory_file(state)["security_failed_attempts"] == 3
    with tester.client() as c:
        c.change_session(DiagnosticSessionControl.Session.extendedDiagnosticSession)
        assert nrc(c.request_seed, 1) == 0x37
        c.change_session(DiagnosticSessionControl.Session.defaultSession)
