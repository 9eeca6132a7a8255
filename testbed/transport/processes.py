"""Spawning and supervising the processes of a distributed round, leaving no process behind.

Three layers make sure no child outlives the orchestrator:

- `Supervisor.stop_all` (run on every exit path of the `with` block: normal, exception, Ctrl-C, and
  SIGTERM, which the supervisor turns into `SystemExit`) sends SIGTERM to each child's process group,
  waits a grace period, SIGKILLs what is left and reaps every child.
- Each child is spawned with PR_SET_PDEATHSIG = SIGKILL, so the kernel kills it when the orchestrator
  dies without cleaning up (SIGKILL, a crash). The signal fires when the *thread* that spawned the child
  exits, so spawn from the main thread (or another thread that lives as long as the children). A child
  that arms the signal itself (`die_with_parent`, first thing) is spawned without a fork of this
  process (`spawn(arms_deathsig=True)`).
- A child started by hand on another host has no such parent: `exit_with_parent` ends it when the
  orchestrator's liveliness token is gone for good (undeclared, its router dead, or not back within a
  grace period after a lost link).

Ctrl-C: every child runs in its own process group (most in their own session too), so the terminal's
SIGINT, sent to its foreground group, reaches only the orchestrator; its KeyboardInterrupt unwinds
through the supervisor's `with` block, which stops the children.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any, Self

import zenoh

from testbed.transport.bus import ORCHESTRATOR, RECONNECT_GRACE_S, Bus, alive_key, refuses

PR_SET_PDEATHSIG = 1
PARENT_GONE_STATUS = 3  # exit status of a child that ended because its orchestrator went away
# "<parent pid>:<signal>:<1 if in a background group>" for a child that arms its death signal itself.
DIE_WITH_VARIABLE = "WETBED_DIE_WITH"
# While the parent's token is away, this process asks the router this often whether it still has the
# token. (Under load a client may reconnect at once and yet hear the token again only a second later.)
ASK_EVERY_S = 0.25
ASK_TIMEOUT_S = 0.5

_libc = ctypes.CDLL(None, use_errno=True)
_prctl = _libc.prctl
_prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
_prctl.restype = ctypes.c_int


def _die_with(parent_pid: int, sig: int, block: bool = False, background: bool = False) -> Callable[[], None]:
    # Runs in the forked child before exec: keep it to the bound prctl call and a few syscalls.
    def preexec() -> None:
        blocked = ({sig} if block else set()) | ({signal.SIGTTOU} if background else set())
        if blocked:
            # The mask survives exec. `sig` waits until the child has a handler for it; with SIGTTOU
            # blocked, a child in a background group of the terminal's session writes to the terminal
            # even under `stty tostop`, instead of being stopped.
            signal.pthread_sigmask(signal.SIG_BLOCK, blocked)
        _prctl(PR_SET_PDEATHSIG, sig, 0, 0, 0)
        if os.getppid() != parent_pid:  # the parent died before prctl took effect
            os._exit(PARENT_GONE_STATUS)

    return preexec


@dataclass
class Child:
    """A spawned process: the leader of its own process group (pgid == pid).

    Its exit is observed without reaping it (waitid with WNOWAIT): an exited but unreaped leader keeps
    its pid, hence its process group id, from being reused, so signalling the group later can never hit
    somebody else's processes. `Supervisor.stop_all` reaps. Do not call `popen.wait()`/`poll()` yourself.
    """

    name: str
    popen: subprocess.Popen
    log_path: Path | None = None
    argv: list[str] = field(default_factory=list)

    @property
    def pid(self) -> int:
        """The child's process id (also its process group id)."""
        return self.popen.pid

    @property
    def returncode(self) -> int | None:
        """Its exit status once it has exited (negative: killed by that signal), else None."""
        if self.popen.returncode is not None:
            return self.popen.returncode
        try:
            info = os.waitid(os.P_PID, self.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT)
        except ChildProcessError:  # reaped behind our back
            return self.popen.poll()
        if info is None or info.si_pid == 0:
            return None
        return info.si_status if info.si_code == os.CLD_EXITED else -info.si_status

    def running(self) -> bool:
        """Whether the child itself has not exited yet."""
        return self.returncode is None

    def wait(self, timeout_s: float) -> int | None:
        """Wait for the child to exit (without reaping it); its exit status, or None at the timeout."""
        deadline = time.monotonic() + timeout_s
        while (rc := self.returncode) is None and time.monotonic() < deadline:
            time.sleep(0.005)
        return rc


def spawn(argv: Sequence[str], name: str, *, env: Mapping[str, str] | None = None,
          log_path: str | Path | None = None, cwd: str | Path | None = None,
          deathsig: int = signal.SIGKILL, stdin: int = subprocess.DEVNULL, stdout: int | None = None,
          block_deathsig: bool = False, own_session: bool = True, arms_deathsig: bool = False) -> Child:
    """Start `argv` in its own session and process group, killed by `deathsig` when this process dies.

    `stdin=subprocess.PIPE` gives the parent a pipe to the child in `child.popen.stdin` (and
    `stdout=subprocess.PIPE` one from it, without `log_path`). With
    `block_deathsig` the child starts with `deathsig` blocked, to unblock once it handles it.
    `own_session=False` keeps the child in this process's session, in its own process group (still
    out of the terminal's reach for Ctrl-C): Linux's autogroup scheduler shares the CPU between
    sessions first, so children that stay in one session compete for it as one.

    `arms_deathsig=True` is for a child that calls `die_with_parent` first thing (wetbed's own
    processes): it is told what to arm in its environment, and spawned without code of ours between
    fork and exec, which lets Python spawn it with vfork. A fork copies this process's page tables with
    its memory locked and, with preexec_fn, its GIL held: with forty robots starting in this session on
    two cores a fork took up to 7.5 s, and the Zenoh router in this process went silent for longer than
    a lease."""
    if arms_deathsig:
        if block_deathsig:
            raise ValueError("a child that arms its own death signal cannot start with it blocked")
        env = {**(os.environ if env is None else env),
               DIE_WITH_VARIABLE: f"{os.getpid()}:{int(deathsig)}:{int(not own_session)}"}
    log = None
    if log_path is not None:
        log_path = Path(log_path)
        log_path.parent.mkdir(parents=True, exist_ok=True)
        log = open(log_path, "ab")  # noqa: SIM115 -- the child holds its own copy; ours closes below
    try:
        # preexec_fn is unsafe with threads when it takes locks (imports, logging); ours only makes
        # syscalls (the signal mask, a prctl call bound before the fork, getppid), which is why it is
        # fine with Zenoh's threads.
        preexec = None if arms_deathsig else _die_with(os.getpid(), deathsig, block_deathsig,
                                                       background=not own_session)
        popen = subprocess.Popen(
            list(argv), env=None if env is None else dict(env), cwd=cwd,
            stdin=stdin, stdout=log or stdout, stderr=subprocess.STDOUT if log else None,
            **({"start_new_session": True} if own_session else {"process_group": 0}),
            preexec_fn=preexec)  # noqa: PLW1509
    finally:
        if log is not None:
            log.close()
    return Child(name, popen, log_path, list(argv))


def die_with_parent() -> None:
    """Arm the death signal `spawn(arms_deathsig=True)` asked for (a no-op in a process started otherwise).

    Exits at once with PARENT_GONE_STATUS if the parent died before this call."""
    armed = os.environ.pop(DIE_WITH_VARIABLE, None)  # not for this process's own children
    if armed is None:
        return
    parent, sig, background = (int(field) for field in armed.split(":"))
    if background:
        # As spawn's preexec_fn would: a child in a background group of the terminal's session writes to
        # the terminal even under `stty tostop`, instead of being stopped.
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTTOU})
    _prctl(PR_SET_PDEATHSIG, sig, 0, 0, 0)
    if os.getppid() != parent:
        os._exit(PARENT_GONE_STATUS)


def _group_alive(pgid: int) -> bool:
    """Whether a process group has a member that is not a zombie."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    # Zombies count for killpg, and an orphaned grandchild stays one for good where PID 1 does not reap
    # (as in some containers): look for a live member instead.
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/stat", "rb") as f:
                stat = f.read()
        except OSError:
            continue
        state, _ppid, pgrp = stat[stat.rindex(b")") + 2:].split(None, 3)[:3]
        if int(pgrp) == pgid and state not in (b"Z", b"X"):
            return True
    return False


def _signal_group(pgid: int, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, sig)


def _raise_system_exit(signum: int, _frame: object) -> None:
    raise SystemExit(128 + signum)


class Supervisor:
    """The children of a run; stops every one of them (and their groups) when the `with` block ends."""

    def __init__(self, grace_s: float = 2.0):
        self.grace_s = grace_s
        self.children: list[Child] = []
        self._previous_sigterm: Callable[[int, FrameType | None], Any] | int | None = None
        self._stopping = False

    def __enter__(self) -> Self:
        if threading.current_thread() is threading.main_thread():
            # `kill <orchestrator>` must unwind through __exit__ like Ctrl-C does.
            self._previous_sigterm = signal.signal(signal.SIGTERM, _raise_system_exit)
        return self

    def __exit__(self, *exc: object) -> None:
        try:
            self.stop_all()
        finally:
            if self._previous_sigterm is not None:
                signal.signal(signal.SIGTERM, self._previous_sigterm)
                self._previous_sigterm = None

    def spawn(self, argv: Sequence[str], name: str, *, env: Mapping[str, str] | None = None,
              log_path: str | Path | None = None, cwd: str | Path | None = None,
              own_session: bool = True, arms_deathsig: bool = False) -> Child:
        """Spawn a child (see `spawn`) and supervise it."""
        if self._stopping:
            raise RuntimeError("the supervisor is stopping")
        child = spawn(argv, name, env=env, log_path=log_path, cwd=cwd, own_session=own_session,
                      arms_deathsig=arms_deathsig)
        self.children.append(child)
        return child

    def zygote(self, argv: Sequence[str], env: Mapping[str, str] | None = None) -> Zygote:
        """Spawn a zygote (see Zygote) in this session, supervised like any child; its forks too."""
        child = spawn(argv, "zygote", env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, own_session=False,
                      arms_deathsig=True)
        self.children.append(child)
        return Zygote(self, child)

    def add(self, child: Child) -> Child:
        """Supervise a child spawned elsewhere."""
        self.children.append(child)
        return child

    def poll(self) -> list[tuple[str, int]]:
        """The (name, returncode) of every child that has exited so far, in spawn order."""
        return [(c.name, rc) for c in self.children if (rc := c.returncode) is not None]

    def running(self) -> list[Child]:
        """The children that have not exited."""
        return [c for c in self.children if c.returncode is None]

    def stop_all(self, grace_s: float | None = None) -> dict[str, int | None]:
        """SIGTERM every child's group, SIGKILL what is left after the grace period, reap; exit statuses.

        SIGINT and SIGTERM are ignored meanwhile (main thread), so a second Ctrl-C cannot cut the
        cleanup short; it takes the grace period at most, plus a moment.
        """
        grace = self.grace_s if grace_s is None else grace_s
        self._stopping = True
        with _shielded():
            # Only groups whose leader is unreaped (its pid still reserved). That includes exited
            # leaders: a grandchild may still be in their group.
            groups = [c.pid for c in self.children if c.popen.returncode is None]
            for pgid in groups:
                _signal_group(pgid, signal.SIGTERM)
                _signal_group(pgid, signal.SIGCONT)  # a stopped process handles SIGTERM only once resumed
            if not _wait_groups(groups, grace):
                for pgid in groups:
                    _signal_group(pgid, signal.SIGKILL)
                _wait_groups(groups, 5.0)
            for c in self.children:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    c.popen.wait(timeout=1.0)
        self._stopping = False
        return {c.name: c.popen.returncode for c in self.children}


class Zygote:
    """A pre-imported process that forks children on request (testbed.runners.zygote): each fork is a
    Child of the supervisor's, leader of its own group, whose exit the zygote reports."""

    def __init__(self, supervisor: Supervisor, child: Child) -> None:
        self.supervisor = supervisor
        self.child = child
        self._pids: dict[str, int] = {}
        self._status: dict[str, int] = {}
        self._changed = threading.Condition()
        self._gone = False
        threading.Thread(target=self._listen, name="zygote", daemon=True).start()

    def fork(self, name: str, request: Mapping[str, str], timeout_s: float = 30.0) -> Child:
        """Fork a child named `name` with `request` (the zygote's protocol) and supervise it."""
        pipe = self.child.popen.stdin
        assert pipe is not None  # spawned with stdin=subprocess.PIPE
        try:
            pipe.write((json.dumps({"name": name, **request}) + "\n").encode())
            pipe.flush()
        except (BrokenPipeError, OSError) as err:
            raise RuntimeError(f"the zygote (pid {self.child.pid}) is gone: {err}") from None
        with self._changed:
            if not self._changed.wait_for(lambda: name in self._pids or self._gone, timeout_s) or self._gone:
                raise RuntimeError(f"the zygote (pid {self.child.pid}) forked no {name} within {timeout_s:g} s")
            pid = self._pids[name]
        return self.supervisor.add(Child(name, _Forked(self, name, pid)))  # type: ignore[arg-type]

    def done(self) -> None:
        """No more forks: the zygote exits once its children have (closing its stdin says so)."""
        pipe = self.child.popen.stdin
        if pipe is not None and not pipe.closed:
            with contextlib.suppress(OSError):
                pipe.close()

    def status(self, name: str) -> int | None:
        """A forked child's exit status once the zygote has reported it (or gone: then SIGKILL's)."""
        with self._changed:
            return self._status.get(name, -signal.SIGKILL if self._gone else None)

    def _listen(self) -> None:
        out = self.child.popen.stdout
        assert out is not None  # spawned with stdout=subprocess.PIPE
        for line in out:
            message = json.loads(line)
            with self._changed:
                if "status" in message:
                    self._status[message["name"]] = int(message["status"])
                else:
                    self._pids[message["name"]] = int(message["pid"])
                self._changed.notify_all()
        with self._changed:  # the zygote ended: its children die with it (PR_SET_PDEATHSIG)
            self._gone = True
            self._changed.notify_all()


class _Forked:
    """What a Child needs of a Popen, for a process the zygote forked (not our child: the zygote reaps it)."""

    def __init__(self, zygote: Zygote, name: str, pid: int) -> None:
        self.zygote, self.name, self.pid = zygote, name, pid
        self.stdin = self.stdout = None

    @property
    def returncode(self) -> int | None:
        return self.zygote.status(self.name)

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while (rc := self.returncode) is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(str(self.pid), timeout or 0.0)
            time.sleep(0.005)
        return rc


def _wait_groups(groups: list[int], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while any(_group_alive(g) for g in groups):
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True


@contextlib.contextmanager
def _shielded():
    """Ignore SIGINT and SIGTERM (main thread only) so a second Ctrl-C cannot interrupt the cleanup."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def exit_with_parent(bus: Bus, parent: str = ORCHESTRATOR, *, appear_s: float | None = 10.0,
                     grace_s: float = RECONNECT_GRACE_S, close_s: float = 1.0, status: int = PARENT_GONE_STATUS,
                     on_exit: Callable[[], None] | None = None) -> None:
    """Exit this process (os._exit) once `parent`'s liveliness token is gone for good.

    Returns once the token has been seen (exits instead if it is not seen within `appear_s`; with
    `appear_s=None` it returns at once). On exit it calls `on_exit`, closes the bus, and ends the process
    with `status`, after `close_s` at the latest even if closing hangs. The token is gone for good when
    the parent undeclares it (closing its session), when the router refuses connections (the parent,
    whose session it is, died: at once), or when a lost link has not brought it back within `grace_s`
    (the parent hangs). A link is lost when a lease runs out, about a second after either side stopped
    running; one lost because a side was only starved of CPU comes back once both run again.
    """
    watch = _ParentWatch(bus, parent, grace_s, lambda reason: _leave(bus, on_exit, status, close_s, reason))
    bus.watch_alive(watch.on_change)
    if appear_s is not None and not watch.seen.wait(appear_s):
        watch.leave(f"{parent} did not appear within {appear_s:g} s")


class _ParentWatch:
    """The parent's token as this process sees it; each loss judged on a thread of its own."""

    def __init__(self, bus: Bus, parent: str, grace_s: float, leave: Callable[[str], None]) -> None:
        self.bus, self.parent, self.grace_s = bus, parent, grace_s
        self.seen = threading.Event()
        self._cond = threading.Condition()
        self._present = False
        self._losses = 0
        self._fired = threading.Lock()
        self._leave = leave

    def leave(self, reason: str) -> None:
        """Exit for `reason`, once (later calls return)."""
        if self._fired.acquire(blocking=False):
            self._leave(reason)

    def on_change(self, name: str, alive: bool) -> None:
        """The liveliness callback."""
        if name != self.parent:
            return
        with self._cond:
            self._present = alive
            self._losses += not alive
            loss = self._losses
            self._cond.notify_all()
        if alive:
            self.seen.set()
        elif self.seen.is_set():
            # Never close the session from inside one of its callbacks: judge (and leave) on another thread.
            threading.Thread(target=self._judge, args=(loss,), daemon=True).start()

    def _judge(self, loss: int) -> None:
        try:
            reason = self._verdict(loss)
        except zenoh.ZError:
            return  # the session was closed meanwhile: this process is ending anyway
        if reason is not None:
            self.leave(reason)

    def _verdict(self, loss: int) -> str | None:
        """Why the parent is gone for good after loss number `loss`, or None once its token is back."""
        if refuses(self.bus.connect):
            return f"{self.parent} is gone (its router refuses connections)"
        deadline = time.monotonic() + self.grace_s
        while time.monotonic() < deadline:
            with self._cond:
                if self._cond.wait_for(lambda: self._present or self._losses != loss, ASK_EVERY_S):
                    return None
            held = self.bus.router_holds(alive_key(self.bus.run, self.parent), ASK_TIMEOUT_S)
            if held is not None:
                # The router answered: it has the token (this process will hear it again), or the parent
                # undeclared it.
                return None if held else f"{self.parent} is gone"
        return f"{self.parent} did not come back within {self.grace_s:g} s"


def _leave(bus: Bus, on_exit: Callable[[], None] | None, status: int, close_s: float, reason: str) -> None:
    threading.Timer(close_s, os._exit, (status,)).start()
    _close_and_exit(bus, on_exit, status, reason)


LEAVING = threading.Event()  # set once this process has begun to leave (exit_with_parent)


@contextlib.contextmanager
def leaving_quietly() -> Iterator[None]:
    """Run a process's main work; once the process has begun to leave (its parent gone), whatever the
    work then raises or returns is the leaving's doing (its log closed, its session closed under it):
    the thread waits for the exit, with the leaving's status, instead of reporting it as a bug."""
    try:
        yield
    except BaseException:
        if not LEAVING.is_set():
            raise
    if LEAVING.is_set():
        threading.Event().wait()  # os._exit comes from the leaving thread within its close_s


def _close_and_exit(bus: Bus, on_exit: Callable[[], None] | None, status: int, reason: str) -> None:
    LEAVING.set()
    try:
        sys.stderr.write(f"exiting: {reason}\n")
        sys.stderr.flush()
        if on_exit is not None:
            on_exit()
        bus.close()
    finally:
        os._exit(status)
