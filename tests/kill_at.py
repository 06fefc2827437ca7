"""`python tests/kill_at.py POINT ARGS...`: runs `jaxppo ARGS...` and SIGKILLs it at a named
instant, for the crash-consistency tests (the package itself has no kill hooks).

  after-metrics:N        right after the N-th append of metrics rows (before their checkpoint)
  before-rename:FILE:N   right before the N-th atomic replace of FILE (its temporary file
                         written and fsynced, the rename not done)
"""

import os
import sys


def main() -> int:
    point, *args = sys.argv[1:]
    target, _, count = point.rpartition(":")
    hits = 0

    def hit() -> None:
        nonlocal hits
        hits += 1
        if hits == int(count):
            os.kill(os.getpid(), 9)

    if target == "after-metrics":
        from jaxppo.store.run_folder import RunFolder

        append = RunFolder.append_metrics

        def append_then_hit(self, rows):
            append(self, rows)
            hit()

        RunFolder.append_metrics = append_then_hit
    elif target.startswith("before-rename:"):
        name, real_replace = target.removeprefix("before-rename:"), os.replace

        def replace(src, dst, **kwargs):
            if os.path.basename(dst) == name:
                hit()
            return real_replace(src, dst, **kwargs)

        os.replace = replace
    else:
        raise SystemExit(f"unknown kill point {point!r}")
    from jaxppo.cli import main as jaxppo

    return jaxppo(args)


if __name__ == "__main__":
    sys.exit(main())
