"""One process of a `jax.distributed` job, watched from outside so that its end is one line.

When a process of the job is lost (killed, its host gone) or comes back while the job runs
(restarted, or a process of another job given the same coordinator port), JAX's runtime
ends every other process from C++: a fatal log line, a C++ stack and SIGABRT, which no
Python code of the dying process can catch or pre-empt. So `jaxppo train --coordinator ...`
runs the work in a child process (the same command line) and relays the child's stderr:
JAX's C++ log lines are held back, and a fatal end becomes one `jaxppo: error:` line naming
the lost process, with exit status 1. Everything else the child prints passes through,
but for gloo's `[Gloo] Rank k is connected ...` lines on stdout (which `--json` holds alone).

JAX's own coordination service does the detecting (its heartbeats, bounded by
`--heartbeat-timeout`); nothing here speaks to the network.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading

from jaxppo.errors import EXIT_FAILED

CHILD_ENV = "JAXPPO_HOST_PARENT"  # set in the child: the watching parent's pid

# absl/glog lines: `E1218 03:56:31.604780   13053 coordination_service.cc:1549] ...`
_LOG_LINE = re.compile(r"^[IWEF]\d{4} \d\d:\d\d:\d\d\.\d+\s+\d+ \S+:\d+\] ")
_OWN_LINE = ("jaxppo:", "train:")  # lines of jaxppo's own: never part of a C++ message


def is_child() -> bool:
    """Whether this process is the watched child: its parent's pid in its environment. A
    value that is not this process's parent (a variable left set in a shell) is ignored, so
    it can never make a user's run end itself."""
    return os.environ.get(CHILD_ENV, "") == str(os.getppid())


def parent_pid() -> int:
    return int(os.environ[CHILD_ENV])


def run_watched(argv: list[str], describe: str, heartbeat_s: int) -> int:
    """Runs `jaxppo <argv>` as a watched child and returns the exit status to end with.
    `describe` names this process in the one line (`process 0 of 2 of the job at ADDR`)."""
    env = {**os.environ, CHILD_ENV: str(os.getpid())}
    child = subprocess.Popen([sys.executable, "-P", "-m", "jaxppo", *argv], env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    out = threading.Thread(target=_relay_stdout, args=(child.stdout,), daemon=True)
    out.start()
    relay = _Relay()
    while True:
        try:
            for raw in child.stderr:
                relay.line(raw.decode(errors="replace"))
            break
        except KeyboardInterrupt:
            # Ctrl-C reached the process group (the child has it too); a SIGTERM reached only
            # this process: pass it on. The child stops, keeps its checkpoint, says so.
            if child.poll() is None:
                child.send_signal(signal.SIGTERM)
    child.wait()
    out.join()
    code = child.returncode
    if relay.fatal or code == -signal.SIGABRT:
        print(f"jaxppo: error: {describe}: {lost_line(relay.held(), heartbeat_s)}",
              file=sys.stderr, flush=True)  # fmt: skip
        return EXIT_FAILED
    relay.flush()
    if code < 0:
        name = signal.Signals(-code).name if -code in signal.valid_signals() else str(-code)
        print(f"jaxppo: error: {describe} was killed by {name}", file=sys.stderr, flush=True)
        return EXIT_FAILED
    return code


def _relay_stdout(stream) -> None:
    for raw in stream:
        if not raw.startswith(b"[Gloo] "):  # gloo's C++ printf on joining its peers
            sys.stdout.buffer.write(raw)
            sys.stdout.buffer.flush()


class _Relay:
    """Passes the child's stderr on line by line, holding back JAX's C++ log messages (a log
    line and the lines that continue it, a stack among them) until a line of jaxppo's own
    follows, so that a fatal message and what led to it can be replaced by one line."""

    def __init__(self):
        self.block: list[str] = []
        self.fatal = False

    def line(self, text: str) -> None:
        if _LOG_LINE.match(text):
            self.block.append(text)
            self.fatal |= text.startswith("F")
        elif self.block and not text.startswith(_OWN_LINE):
            self.block.append(text)  # a continuation of the message, or its stack
        else:
            self.flush()
            sys.stderr.write(text)
            sys.stderr.flush()

    def held(self) -> str:
        return "".join(self.block)

    def flush(self) -> None:
        if self.block and not self.fatal:
            sys.stderr.write(self.held())
            sys.stderr.flush()
        self.block = []


def lost_line(text: str, heartbeat_s: int) -> str:
    """What JAX's fatal message `text` means for the job, in one line."""
    resume = "the job stopped; start every process again with the same flags to resume"
    beats = re.search(r"stopped sending heartbeats\):\s*((?:\d+\s+)+)", text + "\n")
    if beats:
        ids = beats.group(1).split()
        who = f"process {ids[0]}" if len(ids) == 1 else "processes " + ", ".join(ids)
        return (
            f"lost {who} of the job: no heartbeat for {heartbeat_s} s (killed, or its host "
            f"down); {resume}"
        )
    again = re.search(r"(\d+) unexpectedly tried to connect", text)
    if again:
        return (
            f"process {again.group(1)} connected again while the job ran (restarted, or a "
            f"process of another job given the same --coordinator); {resume}"
        )
    if "leader task was preempted/died" in text or "Failed to send RPC to coordination" in text:
        return f"lost process 0, the job's coordinator (killed, or its host down); {resume}"
    status = re.search(r"absl::Status: ([^\n]+)", text)
    reason = status.group(1) if status else "JAX's runtime ended the process"
    return f"the job failed: {reason[:300]}; {resume}"
