"""The MCAP log written by a process of its own, so that compression and mcap's record packing
run on another core than the simulation; the caller only encodes JSON and pipes batches.

`PipedRecorder` has the Recorder's interface. Its child, `python -m testbed.log.recorder_process
--log PATH`, reads pickled batches from its stdin and writes them with a `Recorder`. When the
parent dies, by any signal, the child sees the end of its input (or PR_SET_PDEATHSIG's SIGTERM),
finishes the log and exits: the log is then complete, not merely readable up to a flush.
"""

from __future__ import annotations

import argparse
import pickle
import signal
import subprocess
import sys
import threading
from os import PathLike
from pathlib import Path
from typing import IO, Any

from planner.errors import FaultError
from testbed.log.recorder import Recorder, _encode, _ns, pose_json

# Batches leave every this much simulated time, and the child flushes as often: a kill of both
# processes loses at most one batch in the pipe plus one unflushed in the child, one second.
BATCH_S = 0.5
CLOSE_TIMEOUT_S = 30.0
LINGER_S = 1.0  # after the parent's death, how long its input is read before we stop
_BYTES, _OBJECT, _POSE = 0, 1, 2


class RecorderDiedError(FaultError):
    """The recorder process is gone; the log holds what it flushed."""


class PipedRecorder(Recorder):
    """A Recorder whose writing happens in a child process (same methods, same log)."""

    def __init__(self, path: str | PathLike[str], *, scenario_text: str, run: dict,
                 flush_every_s: float = BATCH_S) -> None:
        if flush_every_s <= 0:
            raise ValueError(f"flush_every_s must be positive, got {flush_every_s}")
        self.path = Path(path)
        self._batch_ns = round(flush_every_s * 1e9)
        self._next_send_ns = self._batch_ns
        self._batch: list[tuple] = []
        self._lock = threading.Lock()
        self._closed = False
        # Imported here: the child runs this module too, and needs neither Zenoh nor the bus.
        from testbed.transport.processes import spawn

        self._child = spawn([sys.executable, "-m", "testbed.log.recorder_process", "--log", str(self.path),
                             "--flush-every-s", repr(flush_every_s)],
                            "recorder", stdin=subprocess.PIPE, deathsig=signal.SIGTERM, block_deathsig=True)
        pipe = self._child.popen.stdin
        assert pipe is not None  # spawned with stdin=subprocess.PIPE
        self._pipe: IO[bytes] = pipe
        self._send(("open", scenario_text, dict(run)))

    @property
    def pid(self) -> int:
        """The recorder process's id."""
        return self._child.pid

    def _send(self, item: Any) -> None:
        try:
            pickle.dump(item, self._pipe, protocol=pickle.HIGHEST_PROTOCOL)
            self._pipe.flush()
        except (BrokenPipeError, OSError) as err:
            self._closed = True
            status = self._child.wait(1.0)
            if status is not None:
                self._child.popen.wait()  # reap it: close() will have nothing left to do
            raise RecorderDiedError(f"{self.path}: the recorder process (pid {self.pid}) is gone "
                                    f"(exit status {status}); the log holds what it flushed") from err

    # Messages travel unencoded: pickling a tuple of floats costs less than writing its JSON,
    # which the child does instead. Each item: (t_ns, kind, topic or robot id, schema, payload).

    def _write_data(self, t_ns: int, topic: str, schema_name: str, data: bytes) -> None:
        if self.live is not None:
            self.live.message(t_ns, topic, schema_name, data)
        self._queue((t_ns, _BYTES, topic, schema_name, data))

    def _write(self, t_ns: int, topic: str, schema_name: str, msg: Any) -> None:
        if self.live is not None:  # encoded here only for a live view: otherwise the child does it
            self.live.message(t_ns, topic, schema_name, _encode(msg).encode())
        self._queue((t_ns, _OBJECT, topic, schema_name, msg))

    def pose(self, t_s: float, robot_id: str, x: float, y: float, yaw: float) -> None:
        """True pose from physics -> /truth/<id>/pose, encoded by the child."""
        t_ns = _ns(t_s)
        if self.live is not None:
            self.live.message(t_ns, f"/truth/{robot_id}/pose", "foxglove.PoseInFrame", pose_json(t_ns, x, y, yaw))
        self._queue((t_ns, _POSE, robot_id, "", (float(x), float(y), float(yaw))))

    def _queue(self, item: tuple) -> None:
        with self._lock:
            if self._closed:
                raise ValueError(f"{self.path}: recorder is closed")
            self._batch.append(item)
            t_ns = item[0]
            if t_ns >= self._next_send_ns or t_ns < self._next_send_ns - 2 * self._batch_ns:
                self._send_batch(t_ns)

    def _send_batch(self, t_ns: int) -> None:
        batch, self._batch = self._batch, []
        self._next_send_ns = t_ns + self._batch_ns
        if batch:
            self._send(batch)

    def flush(self) -> None:
        """Send everything written so far and have the child flush it to the OS."""
        with self._lock:
            if not self._closed:
                self._send_batch(self._next_send_ns - self._batch_ns)
                self._send(("flush",))

    def close(self) -> None:
        """Send the rest, let the child finish the log, and wait for it; a second call does nothing."""
        with self._lock:
            if self._closed:
                return
            try:
                self._send_batch(0)
                self._send(("close",))
            finally:
                self._closed = True
                try:
                    self._pipe.close()
                except OSError:
                    pass
                status = self._child.wait(CLOSE_TIMEOUT_S)
                if status is None:
                    self._child.popen.kill()
                    self._child.popen.wait()
                    raise RecorderDiedError(f"{self.path}: the recorder process did not finish the log "
                                            f"within {CLOSE_TIMEOUT_S:g} s and was killed")
                self._child.popen.wait()  # reap it
                if status != 0:
                    raise RecorderDiedError(f"{self.path}: the recorder process exited with status {status}")


class _Linger(Exception):
    """The parent died a while ago and the input has not ended."""


def _linger(_signum: int, _frame: object) -> None:
    raise _Linger


def _parent_gone(_signum: int, _frame: object) -> None:
    # What the parent sent is still read to its end; but should the pipe stay open (its write
    # end leaked into another process), we stop waiting after LINGER_S.
    signal.setitimer(signal.ITIMER_REAL, LINGER_S)


def _serve(path: str, flush_every_s: float) -> int:
    """The child's loop: batches from stdin into a Recorder until "close" or the end of input."""
    source = sys.stdin.buffer
    recorder: Recorder | None = None
    try:
        while True:
            try:
                item = pickle.load(source)
            except (EOFError, pickle.UnpicklingError, _Linger):
                return 0  # the parent is gone (perhaps mid-batch): finish the log with what came
            if isinstance(item, list):
                if recorder is None:
                    return 3
                for t_ns, kind, topic, schema_name, payload in item:
                    if kind == _POSE:
                        recorder._write_data(t_ns, f"/truth/{topic}/pose", "foxglove.PoseInFrame",
                                             pose_json(t_ns, *payload))
                    elif kind == _OBJECT:
                        recorder._write(t_ns, topic, schema_name, payload)
                    else:
                        recorder._write_data(t_ns, topic, schema_name, payload)
                recorder.flush()
            elif item[0] == "open":
                recorder = Recorder(path, scenario_text=item[1], run=item[2], flush_every_s=flush_every_s)
            elif item[0] == "flush" and recorder is not None:
                recorder.flush()
            elif item[0] == "close":
                return 0
    finally:
        if recorder is not None:
            recorder.close()


def main(argv: list[str] | None = None) -> int:
    """Entry point of the recorder process."""
    parser = argparse.ArgumentParser(description="wetbed's MCAP recorder process (started by the testbed)")
    parser.add_argument("--log", required=True, help="the MCAP file to write")
    parser.add_argument("--flush-every-s", type=float, default=BATCH_S)
    args = parser.parse_args(argv)
    # SIGTERM (the parent's death signal, or a stop) means: write what was sent, then finish the
    # log. It was blocked from the start (spawn) so that an early one waits for this handler.
    signal.signal(signal.SIGALRM, _linger)
    signal.signal(signal.SIGTERM, _parent_gone)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C: the parent closes us itself
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})
    return _serve(args.log, args.flush_every_s)


if __name__ == "__main__":
    sys.exit(main())
