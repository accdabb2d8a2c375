"""MAVLink 2 signing on the wire: a signed flight, and a plant that rejects what ArduPilot would."""

from __future__ import annotations

import re
import signal
import socket
import time

from conftest import free_udp_port
from procs import companion, plant

from protocol.codec import Codec
from protocol.mavlink import dialect as d
from protocol.signing import key_from_text, signing_timestamp

PASSPHRASE = "tangerine-otter-41"
KEY = key_from_text(PASSPHRASE)


def test_signed_lockstep_flight_and_the_key_stays_out_of_the_file(tmp_path):
    keyfile = tmp_path / "key"
    keyfile.write_text(PASSPHRASE + "\n")
    port = free_udp_port()
    rec = tmp_path / "f.mcap"
    comp = companion(port, "--clock", "lockstep", "--duration", "10", "--record", str(rec), "--controller", "pi",
                     "--signing-key-file", str(keyfile), "--require-signing")
    time.sleep(0.3)
    pl = plant(port, "--clock", "lockstep", "--signing-key-file", str(keyfile), "--require-signing")
    try:
        assert comp.wait(60) == 0, "\n".join(comp.lines[-20:])
    finally:
        pl.stop()
        comp.stop()
    blob = rec.read_bytes()
    for secret in (KEY, KEY.hex().encode(), PASSPHRASE.encode()):
        assert secret not in blob
    logs = "\n".join(comp.lines + pl.lines)
    assert PASSPHRASE not in logs and KEY.hex() not in logs
    # every frame we sent was signed (incompat flag bit 0), and the plant rejected nothing of ours
    from mcap.reader import make_reader

    with open(rec, "rb") as f:
        raws = [m.data for _s, c, m in make_reader(f).iter_messages(topics=["mavlink/raw/tx", "mavlink/raw/rx"])]
    assert raws and all(r[0] == 0xFD and r[2] & 1 for r in raws)
    m = re.search(r"signing: unsigned (\d+) / bad (\d+) / replayed (\d+)", "\n".join(pl.lines))
    assert m and m.groups() == ("0", "0", "0")


def test_plant_rejects_unsigned_badly_signed_and_replayed_overrides(tmp_path):
    keyfile = tmp_path / "key"
    keyfile.write_text(KEY.hex() + "\n")
    port = free_udp_port()
    pl = plant(port, "--clock", "realtime", "--signing-key-file", str(keyfile), "--require-signing",
               connect=f"udpin:127.0.0.1:{port}")
    gcs = Codec(255, 190)
    gcs.setup_signing(KEY, link_id=3, timestamp=signing_timestamp(time.time()))
    wrong = Codec(255, 190)
    wrong.setup_signing(key_from_text("not the key"), link_id=3, timestamp=signing_timestamp(time.time()) + 10**6)
    plain = Codec(255, 190)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(0.05)

    def ov(codec, pwm):
        return codec.encode(d.MAVLink_rc_channels_override_message(1, 1, *([pwm] + [65535] * 17)))

    def servo_after(raw: bytes, secs: float = 0.6) -> int:
        sock.sendto(raw, ("127.0.0.1", port))
        end = time.monotonic() + secs
        last = -1
        while time.monotonic() < end:
            try:
                data, _ = sock.recvfrom(65535)
            except TimeoutError:
                continue
            for f in gcs.feed(data):
                if f.ok and f.name == "SERVO_OUTPUT_RAW":
                    last = f.msg.servo1_raw
        return last

    try:
        pl.wait_line("plantsim:", 10)
        old_1300 = ov(gcs, 1300)
        assert servo_after(old_1300) == 1300
        assert servo_after(ov(gcs, 1700)) == 1700
        assert servo_after(ov(plain, 1200)) == 1700  # unsigned: rejected
        assert servo_after(ov(wrong, 1200)) == 1700  # wrong key: rejected
        assert servo_after(old_1300) == 1700  # replayed (old timestamp): rejected
        pl.signal(signal.SIGTERM)
        assert pl.wait(10) == 0
    finally:
        sock.close()
        pl.stop()
    m = re.search(r"signing: unsigned (\d+) / bad (\d+) / replayed (\d+)", "\n".join(pl.lines))
    assert m, pl.lines
    unsigned, bad, replayed = map(int, m.groups())
    assert unsigned >= 1 and bad >= 1 and replayed >= 1


def test_a_wrong_key_is_named_a_signature_mismatch_not_a_missing_autopilot(tmp_path):
    ours, theirs = tmp_path / "ours", tmp_path / "theirs"
    ours.write_text(PASSPHRASE + "\n")
    theirs.write_text("a different passphrase\n")
    port = free_udp_port()
    comp = companion(port, "--clock", "realtime", "--duration", "5", "--connect-timeout", "3",
                     "--signing-key-file", str(ours), "--require-signing")
    time.sleep(0.3)
    pl = plant(port, "--clock", "realtime", "--signing-key-file", str(theirs), "--require-signing")
    try:
        rc = comp.wait(60)
        text = "\n".join(comp.lines) + comp.stdout()
    finally:
        pl.stop()
        comp.stop()
    assert rc == 3, text
    assert "signature mismatch" in text and "signed with another key" in text, text
    assert "no autopilot configured" not in text
    assert PASSPHRASE not in text
