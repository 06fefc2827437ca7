"""A received folder chooses no code that runs: the module its `gym:` env id names is imported
from installed packages only, and `python -m jaxppo` imports nothing from the folder it runs
in. Each case is a real process next to a planted module that leaves a marker file when it
is imported."""

import importlib.util
import json

import pytest

from tests.helpers import TINY_RUN_FLAGS, copy_run
from tests.launch import jaxppo, one_line_error

pytestmark = pytest.mark.integration


def _plant(folder, name, marker):
    """A module `name` in `folder` that writes `marker` when imported."""
    (folder / f"{name}.py").write_text(f"open({str(marker)!r}, 'w').write('imported')\n")


def _name_env(run, env_id):
    config = json.loads((run / "config.json").read_text())
    config["env"] = env_id
    (run / "config.json").write_text(json.dumps(config))


def test_a_received_folders_env_module_is_not_imported_from_the_working_directory(
    tmp_path, finished_run
):
    # Before: every command below imported evil.py (from `python -m`'s working directory).
    work, marker = tmp_path / "work", tmp_path / "imported"
    work.mkdir()
    _plant(work, "evil", marker)
    run = copy_run(finished_run, tmp_path / "received")
    commands = [("eval", run), ("plot", run, "--out", tmp_path / "p.png")]
    commands.append(("train", "--resume", run))
    if importlib.util.find_spec("pygame") is not None:
        commands.append(("eval", run, "--render", tmp_path / "e.gif"))
    for env_id in ("gym:evil:Env", "gym:evil:CartPole-v1"):  # an entry point; a registering module
        _name_env(run, env_id)
        for command in commands:
            line = one_line_error(jaxppo(*command, cwd=work), (2,))
            assert "module 'evil' is not an installed package" in line, (command, line)
            assert "--trust-env-module" in line
            assert not marker.exists(), command
    # The user may trust it: then it is imported, as they asked.
    jaxppo("eval", run, "--trust-env-module", cwd=work)
    assert marker.exists()


def test_a_module_shipped_inside_the_folder_is_not_imported(tmp_path, finished_run):
    # Before: `cd RUN && python -m jaxppo eval .` imported the folder's own evil.py.
    marker = tmp_path / "imported"
    run = copy_run(finished_run, tmp_path / "received")
    _plant(run, "evil", marker)
    _name_env(run, "gym:evil:Env")
    line = one_line_error(jaxppo("eval", ".", cwd=run), (2,))
    assert "module 'evil' is not an installed package" in line, line
    _name_env(run, "gym:.evil:Env")  # relative: resolved against nothing a user installed
    line = one_line_error(jaxppo("eval", ".", cwd=run), (2,))
    assert "'.evil' is not an absolute module name" in line, line
    assert not marker.exists()


def test_python_m_jaxppo_imports_no_module_lying_in_the_folder_it_runs_in(tmp_path, finished_run):
    # Before: `python -m` put the working directory first on sys.path, so a numpy.py there
    # was imported in place of numpy; a share of a multi-process run (started the same way)
    # did so even under the `jaxppo` script.
    work, marker = tmp_path / "work", tmp_path / "imported"
    work.mkdir()
    _plant(work, "numpy", marker)
    proc = jaxppo("eval", finished_run, "--episodes", "2", cwd=work)
    assert proc.returncode == 0, proc.stderr[-2000:]
    args = ["--num-seeds", "2", "--processes", "2", "--out", tmp_path / "two"]
    proc = jaxppo("train", *TINY_RUN_FLAGS, *args, cwd=work)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert not marker.exists()


def test_a_received_sweeps_plan_chooses_no_module_either(tmp_path, finished_sweep):
    """sweep.json names each group's run (its env id included): `sweep --resume` and `plot`
    of a received sweep admit its module as a run folder's commands do."""
    import shutil

    work, marker = tmp_path / "work", tmp_path / "imported"
    work.mkdir()
    _plant(work, "evil", marker)
    sweep = tmp_path / "received"
    shutil.copytree(finished_sweep[0], sweep, symlinks=True)
    plan = json.loads((sweep / "sweep.json").read_text())
    for group in plan["groups"]:
        group["run"]["env"] = "gym:evil:Env"
    (sweep / "sweep.json").write_text(json.dumps(plan))
    for command in (("sweep", "--resume", sweep), ("plot", sweep, "--out", tmp_path / "p.png")):
        line = one_line_error(jaxppo(*command, cwd=work), (2,))
        assert "module 'evil' is not an installed package" in line, (command, line)
        assert not marker.exists(), command
