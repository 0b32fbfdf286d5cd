"""Acquisition on the test-only fake board: exact raw words, decoded views, events, stops."""

from __future__ import annotations

import os
import signal
import threading

import numpy as np
import pytest
from nifpga.status import TransferAbortedError

from orbitrig.fpga import words as W
from orbitrig.host.acquire import AcquisitionHook, Tuning, acquire, record
from orbitrig.host.errors import AcquisitionError, RecordingError
from orbitrig.host.recording import Recording
from orbitrig.host.recording_writer import RecordingWriter
from orbitrig.host.rio import open_session
from orbitrig.host.status import QuietStatus
from orbitrig.host.stream_recorder import StreamRecorder
from tests.host.fakeboard import expected_words

FAST = Tuning(read_timeout_ms=20, poll_interval_s=0.001, flush_interval_s=0.05)


def _acquire(tmp_path, name="rec.h5", tuning=FAST, duration_s=None, **board):
    board.setdefault("duration_s", 0.2)
    out = tmp_path / name
    with open_session("fake:x", **board) as b:
        s = acquire(b, out, duration_s=duration_s, quiet=True, tuning=tuning,
                    handle_signals=False)
        fb = b.session
    return s, out, fb


def test_raw_words_are_exactly_the_board_stream(fake_backend, tmp_path, rig):
    s, out, fb = _acquire(tmp_path, duration_s=None)
    ref = expected_words(rig, 0.2)
    with Recording.open(out) as rec:
        words = rec.words()
        assert words.dtype == np.uint64
        assert words.tobytes() == ref.tobytes() == fb.reference_words().tobytes()
        dec = W.decode(ref)
        for sensor in rig.sensors:
            e = rec.edges(sensor.name)
            assert np.array_equal(e.tick, dec.edges[sensor.channel].tick)
            assert np.array_equal(e.level, dec.edges[sensor.channel].level)
            assert np.array_equal(e.seq, dec.edges[sensor.channel].seq)
        for probe in rig.probes:
            assert np.array_equal(rec.analog(probe.name).code, dec.analog[probe.channel].code)
        assert rec.complete and rec.stop_reason == "source_end"
        assert rec.verify() == []
        assert rec.truth is not None and rec.truth.t.size == 200
        info = rec.summary()
    assert s.stop_reason == "source_end" and s.words == ref.size
    assert info["words"] == ref.size and info["invalid_words"] == 0
    assert info["edges"] == {x.name: len(dec.edges[x.channel]) for x in rig.sensors}
    assert s.edges == info["edges"] and s.analog == info["analog"]
    assert s.duration_s == pytest.approx(0.2, abs=0.011)


def test_configuration_is_written_before_arm(fake_backend, tmp_path, rig):
    s, out, fb = _acquire(tmp_path)
    names = [n for n, _ in fb.writes]
    arm = names.index("Arm")
    written = dict(fb.writes[:arm])
    assert written == rig.core_registers()
    assert fb.writes[arm] == ("Arm", 1)
    assert fb.fifo.depth == rig.capture.host_fifo_depth
    with Recording.open(out) as rec:
        assert rec.attrs["host_fifo_depth"] == rig.capture.host_fifo_depth
        assert rec.firmware["version"] == "1.0.0"


def test_list_data_from_nifpga_is_accepted(fake_backend, tmp_path, rig):
    s, out, fb = _acquire(tmp_path, numpy_data=False, duration_s=None)
    with Recording.open(out) as rec:
        assert np.array_equal(rec.words(), expected_words(rig, 0.2))


def test_stop_on_duration(fake_backend, tmp_path):
    s, out, fb = _acquire(tmp_path, duration_s=0.1, auto_end=False)
    assert s.stop_reason == "duration"
    assert 0.1 <= s.duration_s < 0.2
    assert ("Arm", 0) in fb.writes
    with Recording.open(out) as rec:
        assert rec.complete and rec.stop_reason == "duration"
        # the drained tail is recorded too: the stream is exactly what the board delivered
        assert np.array_equal(rec.words(), fb.reference_words())
        assert rec.verify() == []


def test_overflow_is_recorded_with_counts_and_ranges(fake_backend, tmp_path, rig):
    blocked = [(4_000_000, 6_000_000)]          # the DMA stops accepting for 25 ms
    s, out, fb = _acquire(tmp_path, blocked=blocked)
    dec = W.decode(fb.reference_words())
    assert len(dec.overflows) >= 1
    with Recording.open(out) as rec:
        ov = rec.events_of("overflow")
        assert ov["count"].tolist() == dec.overflows.count.tolist()
        assert ov["tick_start"].tolist() == dec.overflows.first_tick.tolist()
        gaps = rec.gaps("s0")
        assert gaps.shape[0] >= len(ov)
        assert rec.summary()["dropped_events"] == dec.dropped_events > 0
        assert rec.events_of("missing_edges").size > 0
    assert s.overflow_events == len(dec.overflows) and s.dropped_events == dec.dropped_events
    assert "dropped_mismatch" not in s.events


def test_invalid_words_are_counted(fake_backend, tmp_path):
    s, out, fb = _acquire(tmp_path, corrupt_at=(500, 501, 9000))
    assert s.invalid_words == 3
    with Recording.open(out) as rec:
        ev = rec.events_of("invalid_words")
        assert ev["count"].sum() == 3 and 500 in ev["pos"]
        assert rec.summary()["invalid_words"] == 3
        assert rec.words()[500] == np.uint64(0xF0000000DEADBEEF)


def test_silent_channel_and_resume(fake_backend, tmp_path):
    t = Tuning(read_timeout_ms=20, poll_interval_s=0.001, flush_interval_s=0.05, silence_s=0.05)
    s, out, fb = _acquire(tmp_path, tuning=t, duration_s=None, silent={1: (0.05, 0.15)})
    with Recording.open(out) as rec:
        sil = rec.events_of("channel_silent")
        res = rec.events_of("channel_resumed")
        assert sil["channel"].tolist() == [1] and res["channel"].tolist() == [1]
        gap_s = (res["tick_end"][0] - res["tick_start"][0]) / 80e6
        assert gap_s == pytest.approx(0.1, abs=0.002)


def test_read_timeouts_are_recorded(fake_backend, tmp_path):
    s, out, fb = _acquire(tmp_path, stall=(0.0, 0.15), duration_s=None)
    assert s.events.get("read_timeout", 0) >= 1
    with Recording.open(out) as rec:
        assert rec.events_of("read_timeout")["count"].sum() >= 2
        assert rec.complete


def test_stop_event_from_another_thread(fake_backend, tmp_path):
    stop = threading.Event()
    threading.Timer(0.3, stop.set).start()
    with open_session("fake:x", duration_s=100.0, pace="realtime") as b:
        s = acquire(b, tmp_path / "s.h5", quiet=True, tuning=FAST, stop_event=stop,
                    handle_signals=False)
        fb = b.session
    assert s.stop_reason == "stop_requested"
    with Recording.open(tmp_path / "s.h5") as rec:
        assert rec.complete and np.array_equal(rec.words(), fb.reference_words())
        assert 0.1 < rec.duration_s < 5


def test_sigint_stops_cleanly(fake_backend, tmp_path):
    threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT)).start()
    with open_session("fake:x", duration_s=100.0, pace="realtime") as b:
        s = acquire(b, tmp_path / "i.h5", quiet=True, tuning=FAST)
    assert s.stop_reason == "interrupted"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    with Recording.open(tmp_path / "i.h5") as rec:
        assert rec.complete and rec.stop_reason == "interrupted" and rec.verify() == []


def test_fatal_read_error_is_recorded_and_raised(fake_backend, tmp_path):
    with open_session("fake:x", duration_s=100.0, pace="realtime") as b:
        fifo = b.session.fifo
        real = fifo.read
        calls = {"n": 0}

        def failing(n, timeout_ms=0):
            calls["n"] += 1
            if calls["n"] > 40:
                raise TransferAbortedError("NiFpga_ReadFifoU64", [], ())
            return real(n, timeout_ms)
        fifo.read = failing
        with pytest.raises(AcquisitionError, match="reading the DMA FIFO failed "
                                                   r"\(TransferAbortedError"):
            acquire(b, tmp_path / "e.h5", quiet=True, tuning=FAST, handle_signals=False)
    with Recording.open(tmp_path / "e.h5") as rec:
        assert rec.stop_reason == "error"
        err = rec.events_of("error")
        assert err.size == 1 and b"TransferAbortedError" in err["message"][0]
        assert rec.n_words > 0 and rec.verify() == []


def test_existing_output_is_refused_before_any_write(fake_backend, tmp_path):
    (tmp_path / "x.h5").write_bytes(b"precious")
    with open_session("fake:x") as b:
        with pytest.raises(RecordingError, match="x.h5: file exists"):
            acquire(b, tmp_path / "x.h5", quiet=True)
        assert b.session.writes == []
    assert (tmp_path / "x.h5").read_bytes() == b"precious"


class _Drive(AcquisitionHook):
    def __init__(self) -> None:
        self.calls: list[str] = []
        self.done = threading.Event()

    def on_start(self, writer: RecordingWriter, board) -> None:
        self.calls.append("start")
        writer.set_sensor_config("s0", bytes(47), {"release": 9})

        def telemetry() -> None:
            while not self.done.is_set():
                writer.append_drive(None, 52.36, 52.3, 2.0, 1)
                self.done.wait(0.01)
        self.thread = threading.Thread(target=telemetry)
        self.thread.start()

    def on_stop(self, writer: RecordingWriter, board) -> None:
        self.done.set()
        self.thread.join()
        self.calls.append("stop")


def test_hooks_feed_drive_and_sensor_config(fake_backend, tmp_path):
    hook = _Drive()
    with open_session("fake:x", duration_s=0.2, pace="realtime") as b:
        acquire(b, tmp_path / "d.h5", quiet=True, tuning=FAST, hooks=[hook],
                handle_signals=False)
    assert hook.calls == ["start", "stop"]
    with Recording.open(tmp_path / "d.h5") as rec:
        d = rec.drive
        assert d.size >= 5 and np.all(np.diff(d["t"]) > 0)
        assert rec.sensor_config("s0").info == {"release": 9}


def test_record_opens_and_closes(fake_backend, tmp_path):
    s = record("fake:x", tmp_path / "r.h5", resource_options={"duration_s": 0.05}, quiet=True,
               tuning=FAST, handle_signals=False)
    assert s.stop_reason == "source_end" and fake_backend[0].closed


def test_fifo_near_full_event(tmp_path, rig):
    w = RecordingWriter(tmp_path / "f.h5", rig, source="t", start_tick=0, clock_hz=80e6)
    r = StreamRecorder(rig, w, clock_hz=80e6, start_tick=0, heartbeat_ticks=800_000,
                       tuning=Tuning(), status=QuietStatus(), host_fifo_depth=1000)
    for level in (100, 850, 900, 300, 950):
        r.fifo_level(level, 0.0)
    w.close()
    with Recording.open(tmp_path / "f.h5") as rec:
        assert rec.events_of("fifo_near_full")["count"].tolist() == [850, 950]
    assert r.max_fill == 0.95
