"""Signals as a user or a scheduler sends them: twice, during compile, inherited as ignored,
and a parent killed under its children. Each case is a real `jaxppo train` subprocess."""

import fcntl
import signal
import textwrap
import time

import pytest

from tests.helpers import TINY_RUN_FLAGS as TINY
from tests.helpers import metric_updates, share_pid
from tests.launch import NO_CACHE, jaxppo, one_line_error, start

# A run that trains for several seconds (so that a signal meets it mid-run).
SLOW = ["--total-steps", "1536000", "--hidden-sizes", "64,64", "--num-epochs", "8"]
pytestmark = pytest.mark.integration


def _start(args, **popen):
    return start("train", *args, **popen)


def _wait_for(path, timeout=120):
    deadline = time.time() + timeout
    while not path.exists():
        assert time.time() < deadline, f"{path} never appeared"
        time.sleep(0.05)


def test_a_second_ctrl_c_waits_for_the_first_ones_clean_up(tmp_path):
    # Before: a second SIGINT raised inside the first one's clean-up, so the message was lost
    # ("nothing was written") or Python's own handler exited by SIGINT (status -2). The
    # second one is sent exactly there: from inside the clean-up (TensorBoard's close).
    run = tmp_path / "twice"
    code = (
        "import os, signal, sys\n"
        "from jaxppo.store import tensorboard\n"
        "real = tensorboard.TensorBoardLog.close\n"
        "def close(self):\n"
        "    os.kill(os.getpid(), signal.SIGINT)\n"
        "    real(self)\n"
        "tensorboard.TensorBoardLog.close = close\n"
        "from jaxppo.cli import main\n"
        f"sys.exit(main(['train', *{[*TINY, *SLOW]!r}, '--out', {str(run)!r}]))\n"
    )
    proc = start(code=code, stdout=False)
    _wait_for(run / "checkpoint.msgpack")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (proc.returncode, err)
    lines = [line for line in err.splitlines() if line.startswith("jaxppo:")]
    assert "Traceback" not in err and len(lines) == 1, err
    assert "the checkpoint of update" in lines[0] and "--resume" in lines[0], lines


def test_an_inherited_ignored_sigint_stays_ignored(tmp_path):
    # Before: honoured in the first second (while importing), ignored after.
    run = tmp_path / "nohup"
    proc = _start(
        [*TINY, "--out", run],
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    for _ in range(6):  # during the import, the compile and the first updates
        time.sleep(0.25)
        proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=240)
    assert proc.returncode == 0, err
    assert metric_updates(run)[-1] == 40


@pytest.mark.parametrize("delay", [0.0, 0.4, 1.0])
def test_sigterm_during_compile_ends_cleanly(tmp_path, delay):
    # Before: a daemon thread still importing pyplot at exit could crash the interpreter's
    # shutdown (a segmentation fault, exit 139, after the one line).
    run = tmp_path / "compiling"
    proc = start("train", *TINY, "--out", run, env=NO_CACHE)  # a real compile to interrupt
    _wait_for(run / "config.json")  # the folder is made just before compiling
    time.sleep(delay)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    proc.stdout, proc.stderr = out, err
    if proc.returncode == 0:  # a fast machine finished first: nothing to test
        return
    assert proc.returncode == 130, (proc.returncode, err)
    assert "interrupted" in one_line_error(proc, (130,))


def _lock_is_free(path) -> bool:
    if not path.exists():
        return True
    with path.open("a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False
        fcntl.flock(f, fcntl.LOCK_UN)
        return True


def test_children_die_with_a_killed_parent(tmp_path):
    # Before: kill -9 of the parent left both children training under PID 1, holding the
    # shard locks, so a resume was refused until they finished.
    run = tmp_path / "orphans"
    parent = _start([*TINY, *SLOW, "--num-seeds", "2", "--processes", "2", "--out", run])
    _wait_for(run / "shards" / "1" / "checkpoint.msgpack")
    children = [share_pid(run, k) for k in (0, 1)]
    assert None not in children
    parent.kill()
    parent.communicate(timeout=60)
    locks = [run / "shards" / str(k) / ".lock" for k in (0, 1)]
    deadline = time.time() + 20  # a chunk may have to end first
    while time.time() < deadline:
        if not any(share_pid(run, k) for k in (0, 1)) and all(map(_lock_is_free, locks)):
            break
        time.sleep(0.1)
    assert not any(share_pid(run, k) for k in (0, 1)), "a child outlived its parent"
    assert all(map(_lock_is_free, locks)), "a shard is still locked"


# The places a stopping signal used to land badly, made to happen every time: each
# script installs jaxppo's handler and sends itself SIGTERM from inside the place, which
# then finishes (saying so in `done`, or the planted module's FINISHED); the
# KeyboardInterrupt must arrive after it, anywhere in plain code (exit 130), never inside it
# (exit 3) nor be lost as "Exception ignored".
_UNSAFE_PLACES = {
    "a garbage-collection callback": (
        "import gc\n"
        "def callback(phase, info):\n"
        "    if phase == 'start':\n"
        "        os.kill(os.getpid(), signal.SIGTERM); sum(range(10**5)); done.append(1)\n"
        "gc.callbacks.append(callback); gc.collect(); gc.callbacks.remove(callback)\n"
    ),
    "XLA's compile": (
        "import jax\n"
        "from jax._src import compiler\n"
        "real = compiler.backend_compile_and_load\n"
        "def signalled(*args, **kwargs):  # from inside JAX's compile call\n"
        "    os.kill(os.getpid(), signal.SIGTERM); sum(range(10**5))\n"
        "    compiled = real(*args, **kwargs); done.append(1)\n"
        "    return compiled\n"
        "compiler.backend_compile_and_load = signalled\n"
        "jax.jit(lambda x: x + 1).lower(1.0).compile()\n"
        "compiler.backend_compile_and_load = real\n"
    ),
    "an import": (
        "sys.path.insert(0, sys.argv[1])\n"
        "open(os.path.join(sys.argv[1], 'planted.py'), 'w').write(\n"
        "    'import os, signal\\nos.kill(os.getpid(), signal.SIGTERM)\\n'\n"
        "    'sum(range(10**5))\\nFINISHED = True\\n')\n"
        "import planted\n"
        "assert planted.FINISHED\n"
    ),
}


@pytest.mark.parametrize("place", sorted(_UNSAFE_PLACES))
def test_a_signal_in_unsafe_code_is_delivered_once_out_of_it(tmp_path, place):
    # Before: inside a gc callback the KeyboardInterrupt was printed as "Exception ignored"
    # and the run trained on to exit 0; inside an import it could leave the import lock
    # held, and the process hung at exit waiting for a thread that imported beside it.
    # The place runs inside the `try`: the signal is sent again moments after the place
    # ends, which may still be before the next line (a loaded machine).
    code = (
        "import os, signal, sys, time\n"
        "from jaxppo.system import signals\n"
        "signals.stop_on_first_signal()\n"
        "done = []\n"
        "try:\n" + textwrap.indent(_UNSAFE_PLACES[place], "    ") + "    time.sleep(30)\n"
        "except KeyboardInterrupt:\n"
        "    finished = done or getattr(sys.modules.get('planted'), 'FINISHED', False)\n"
        "    sys.exit(130 if finished else 3)\n"
    )
    proc = jaxppo(tmp_path, code=code, timeout=60)
    assert proc.returncode == 130, (proc.returncode, proc.stderr)
    assert "Exception ignored" not in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


def test_once_the_command_has_ended_a_stopping_signal_is_ignored(monkeypatch):
    # Python's exit puts default handlers back: a Ctrl-C in the last moments of a finished
    # run ended the process by SIGINT (status -2) instead of the command's own status.
    import signal

    import jaxppo.__main__ as entry
    import jaxppo.cli

    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    monkeypatch.setattr(jaxppo.cli, "main", lambda: 7)
    try:
        assert entry.main() == 7
        assert all(signal.getsignal(sig) == signal.SIG_IGN for sig in before)
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)
