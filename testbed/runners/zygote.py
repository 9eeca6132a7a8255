"""The zygote: one process that imports what a robot process needs (numpy, scipy, filterpy, Zenoh, the
agents) once, then forks every robot process of a round from itself, so that a hundred robots start
without a hundred interpreters importing the same modules (`python -m testbed.runners.zygote`).

It forks before any Zenoh session or thread exists in it (a forked child gets only the forking thread:
a runtime's threads would be missing). Protocol, one JSON object per line: requests on stdin
(`{"name", "role", "id", "connect", "run", "title"}`, the title what `ps` shows), on stdout `{"name", "pid"}` once forked and
`{"name", "pid", "status"}` once it has exited (status as subprocess gives it: negative for a signal).
Each child leads its own process group, dies with the zygote (PR_SET_PDEATHSIG), writes its output to
the zygote's stderr. Once stdin closes the zygote exits with its last child; on SIGTERM it ends them.
"""

from __future__ import annotations

import json
import os
import select
import signal
import sys
import time
import traceback

import setproctitle

from testbed.transport.processes import (
    PARENT_GONE_STATUS,
    PR_SET_PDEATHSIG,
    _prctl,
    _raise_system_exit,
    die_with_parent,
)

STOP_GRACE_S = 2.0


def main() -> int:
    """Serve fork requests until stdin closes or SIGTERM; then end every child still running."""
    die_with_parent()
    import testbed.runners.distributed  # noqa: F401 -- what every robot imports, once, before any fork
    import testbed.runners.robot_process  # noqa: F401

    proto = os.dup(1)
    os.dup2(2, 1)  # the children's stdout: the zygote's stderr, not the protocol's pipe
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda *_: None)
    signal.signal(signal.SIGTERM, _raise_system_exit)
    children: dict[int, str] = {}
    try:
        _serve(proto, wake_r, children)
    finally:
        _stop(children)
    return 0


def _serve(proto: int, wake_r: int, children: dict[int, str]) -> None:
    """Fork on each request; once stdin closes (the round's robots are all forked), reap the children
    and return when none is left."""
    buffer, reading = b"", True
    while reading or children:
        ready, _, _ = select.select([0, wake_r] if reading else [wake_r], [], [])
        if wake_r in ready:
            os.read(wake_r, 4096)
            _reap(proto, children)
        if 0 in ready:
            data = os.read(0, 65536)
            reading = bool(data)
            buffer += data
            *lines, buffer = buffer.split(b"\n")
            for line in lines:
                request = json.loads(line)
                pid = _fork(request, proto, wake_r)
                children[pid] = request["name"]
                _say(proto, {"name": request["name"], "pid": pid})


def _fork(request: dict, proto: int, wake_r: int) -> int:
    zygote = os.getpid()
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            os.setpgid(0, 0)
            signal.set_wakeup_fd(-1)
            for fd in (proto, wake_r, 0):
                os.close(fd)
            os.open(os.devnull, os.O_RDONLY)  # fd 0 again
            signal.signal(signal.SIGCHLD, signal.SIG_DFL)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTTOU})  # a background group's output
            _prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
            if os.getppid() != zygote:
                os._exit(PARENT_GONE_STATUS)
            # What `ps` shows: the robot's own command line, as if started by hand, not the zygote's.
            setproctitle.setproctitle(request.get("title") or f"wetbed agent --id {request['id']}")
            from testbed.runners.distributed import agent_main

            code = agent_main(request["role"], request["id"], request["connect"], request["run"])
        except SystemExit as exit_:
            code = exit_.code if isinstance(exit_.code, int) else 1
        except BaseException:
            traceback.print_exc()
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    try:
        os.setpgid(pid, pid)  # as the child does: whichever runs first, the group exists before a signal
    except OSError:
        pass
    return pid


def _reap(proto: int, children: dict[int, str]) -> None:
    while children:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        code = os.waitstatus_to_exitcode(status)
        _say(proto, {"name": children.pop(pid, "?"), "pid": pid, "status": code})


def _say(proto: int, message: dict) -> None:
    os.write(proto, (json.dumps(message) + "\n").encode())


def _stop(children: dict[int, str]) -> None:
    """SIGTERM every child's group, SIGKILL what is left after the grace period, reap."""
    for pid in children:
        try:
            os.killpg(pid, signal.SIGTERM)
        except OSError:
            pass
    deadline = time.monotonic() + STOP_GRACE_S
    while children and time.monotonic() < deadline:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid:
            children.pop(pid, None)
        else:
            time.sleep(0.01)
    for pid in children:
        try:
            os.killpg(pid, signal.SIGKILL)
        except OSError:
            pass


if __name__ == "__main__":
    raise SystemExit(main())
