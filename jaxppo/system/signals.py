"""How a jaxppo process takes Ctrl-C and SIGTERM: the first one stops the work, later ones
wait for its clean-up.

The first SIGINT or SIGTERM raises `KeyboardInterrupt` where the process is (the training
loop turns it into "interrupted; the checkpoint of update N is kept"). A second one while
that clean-up runs (a user pressing Ctrl-C twice, a scheduler's SIGTERM after its SIGINT)
would otherwise raise inside the clean-up, lose its message, and reach Python's own
handler, which exits by SIGINT (status -2 instead of 130). So after the first, both are only
noted.

The exception is never raised inside Python's import machinery, a garbage-collection
callback, a `__del__` or JAX's call into XLA's compiler: there it would either leave the
import lock held (so a thread importing beside the main one waits for it forever, and so
does the interpreter's exit), be printed as "Exception ignored" and lost while the run went
on, or abandon a compile whose threads XLA still runs (the interpreter's exit then crashed
with a segmentation fault). A signal that arrives there is sent again a moment later, until
the main thread is out of them: a compile under way finishes first.

A signal that the process inherited as ignored (`nohup`, a background job of a
non-interactive shell) stays ignored: whoever started the process asked for that.
"""

from __future__ import annotations

import gc
import os
import signal
import threading
from types import FrameType

STOPPING = (signal.SIGINT, signal.SIGTERM)


def inherited_ignored() -> frozenset[int]:
    """The stopping signals this process inherited as ignored (`SIG_IGN`)."""
    return frozenset(sig for sig in STOPPING if signal.getsignal(sig) == signal.SIG_IGN)


def stop_on_first_signal(ignored: frozenset[int] = frozenset()) -> None:
    """Installs the handler above for SIGINT and SIGTERM, except those in `ignored`
    (`inherited_ignored()`, taken before anything changed the handlers)."""
    stopping = [False]

    def handler(signum, frame):
        if stopping[0]:
            return  # the clean-up of the first one is under way
        if unsafe_to_interrupt(frame):
            _send_again(signum)
            return
        stopping[0] = True
        raise KeyboardInterrupt

    for sig in STOPPING:
        if sig not in ignored:
            signal.signal(sig, handler)


RETRY_S = 0.01  # how soon a signal that arrived in unsafe code is sent again


# JAX's module that calls XLA's compiler (and its persistent cache); a KeyboardInterrupt
# raised while a frame of it is on the stack comes out of the compile call itself.
_XLA_COMPILE_FILE = os.path.join("jax", "_src", "compiler.py")


def unsafe_to_interrupt(frame: FrameType | None) -> bool:
    """Whether raising in `frame` (a signal handler's frame argument) could leave the
    interpreter stuck, crash it, or lose the exception: any frame of the stack inside the
    import machinery, a `__del__`, one of `gc.callbacks`, or JAX's compile call."""
    callbacks = {getattr(cb, "__code__", None) for cb in gc.callbacks}
    while frame is not None:
        code = frame.f_code
        if code.co_filename.startswith("<frozen importlib") or code.co_name == "__del__":
            return True
        if code.co_filename.endswith(_XLA_COMPILE_FILE):
            return True
        if code in callbacks:
            return True
        frame = frame.f_back
    return False


def _send_again(signum: int) -> None:
    # A thread, not an alarm: SIGALRM may be someone else's (a test runner's timeout).
    timer = threading.Timer(RETRY_S, os.kill, (os.getpid(), signum))
    timer.daemon = True
    timer.start()


def note_signals(ignored: frozenset[int]) -> tuple[list[int], dict]:
    """Only notes SIGINT and SIGTERM (those not in `ignored`) while the caller imports: returns
    `(noted, previous handlers)` for `restore`."""
    noted: list[int] = []
    previous = {
        sig: signal.signal(sig, lambda signum, frame: noted.append(signum))
        for sig in STOPPING
        if sig not in ignored
    }
    return noted, previous


def ignore_from_now() -> None:
    """Ignores SIGINT and SIGTERM from now on (a process whose work has ended). Ignored,
    unlike a handler of Python's, survives the interpreter's exit."""
    for sig in STOPPING:
        signal.signal(sig, signal.SIG_IGN)


def restore(previous: dict) -> None:
    for sig, handler in previous.items():
        signal.signal(sig, handler)


PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def die_with_parent(parent_pid: int, sig: int = signal.SIGTERM) -> None:
    """Makes the kernel send this process `sig` when its parent dies (Linux's
    `PR_SET_PDEATHSIG`), so a child of a killed `jaxppo train` never trains on under PID 1
    holding its shard's lock. If the parent is already gone (it died before this ran),
    ends now."""
    import ctypes
    import os
    import sys

    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, sig, 0, 0, 0)
    if os.getppid() != parent_pid:
        os.kill(os.getpid(), sig)
