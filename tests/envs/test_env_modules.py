"""Where a `gym:` id's module is imported from (`envs.env_modules`): a received folder's
from installed packages only, one the user named from the working directory too."""

import sys

import pytest

from jaxppo.envs import env_modules


@pytest.fixture
def planted(tmp_path, monkeypatch):
    """A working directory holding `planted_env_module.py`, which leaves a marker when
    imported, on sys.path as `python -c` puts it: `(folder, marker)`."""
    marker = tmp_path / "imported"
    work = tmp_path / "work"
    work.mkdir()
    (work / "planted_env_module.py").write_text(f"open({str(marker)!r}, 'w').write('1')\n")
    monkeypatch.chdir(work)
    monkeypatch.syspath_prepend(str(work))
    monkeypatch.delitem(sys.modules, "planted_env_module", raising=False)
    monkeypatch.delenv(env_modules.TRUST_VARIABLE, raising=False)
    yield work, marker
    sys.modules.pop("planted_env_module", None)


def test_module_of_names_the_module_a_gym_id_imports():
    assert env_modules.module_of("gym:pkg.envs:Env") == "pkg.envs"
    assert env_modules.module_of("gym:pkg:Env-v0") == "pkg"
    for env_id in ("gym:CartPole-v1", "CartPole-v1", "gymnax:Catch-bsuite", None, 3):
        assert env_modules.module_of(env_id) is None


def test_a_received_module_from_the_working_directory_is_refused_unimported(planted, tmp_path):
    work, marker = planted
    for folder in (tmp_path / "elsewhere", work):  # the working directory, or the folder itself
        with pytest.raises(ValueError, match="'planted_env_module' is not an installed package"):
            env_modules.admit_received("gym:planted_env_module:Env", folder)
    assert not marker.exists()
    with pytest.raises(ValueError, match="not an absolute module name"):
        env_modules.admit_received("gym:.planted_env_module:Env", tmp_path)
    assert not marker.exists()


def test_an_installed_module_is_admitted_and_imported(planted, tmp_path):
    env_modules.admit_received("gym:gymnasium.envs.classic_control:CartPoleEnv", tmp_path)
    assert "gymnasium.envs.classic_control" in sys.modules
    env_modules.admit_received("gym:CartPole-v1", tmp_path)  # no module: nothing to admit


def test_a_module_imported_from_the_working_directory_before_is_still_refused(planted, tmp_path):
    work, marker = planted
    env_modules.import_named("planted_env_module")  # the user's own command imported it
    marker.unlink()
    with pytest.raises(ValueError, match="not an installed package"):
        env_modules.admit_received("gym:planted_env_module:Env", tmp_path)


def test_trusted_modules_are_left_to_the_import_the_user_asked_for(planted, tmp_path):
    _, marker = planted
    env_modules.trust_named("gym:planted_env_module:Env")
    env_modules.admit_received("gym:planted_env_module:Env", tmp_path)  # no refusal
    assert "planted_env_module" in env_modules.trusted() and not marker.exists()
    env_modules.trust(env_modules.EVERY_MODULE)
    env_modules.admit_received("gym:other_module:Env", tmp_path)


def test_a_named_module_is_found_in_the_working_directory_after_installed_ones(
    planted, monkeypatch
):
    work, marker = planted
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(work))])
    env_modules.import_named("planted_env_module")  # as the `jaxppo` script runs it
    assert marker.exists()
