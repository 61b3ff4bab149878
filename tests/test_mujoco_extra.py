"""Without the mujoco extra: a typed error naming tvic[mujoco] (runs whether or not MuJoCo
is installed: the import is made to fail)."""
import sys

import pytest

from tvic.errors import MissingDependencyError


def test_missing_mujoco_gives_a_typed_error_naming_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)
    with pytest.raises(MissingDependencyError, match=r"tvic\[mujoco\]"):
        from tvic.mujoco import require_mujoco

        require_mujoco()
    from tvic.mujoco import MujocoPlant, simulate_mujoco  # importable without MuJoCo

    with pytest.raises(MissingDependencyError, match=r"tvic\[mujoco\]"):
        MujocoPlant.planar2r()
    assert callable(simulate_mujoco)


def test_cli_and_pictures_without_mujoco(monkeypatch, tmp_path):
    from pathlib import Path

    from typer.testing import CliRunner

    import tvic.render as R
    from tvic.cli import app

    monkeypatch.setitem(sys.modules, "mujoco", None)
    wall = Path(__file__).resolve().parents[1] / "examples" / "contact_wall.toml"
    res = CliRunner().invoke(app, ["mujoco", str(wall), "--out", str(tmp_path)])
    assert res.exit_code == 2 and "tvic[mujoco]" in res.output
    monkeypatch.setattr(R, "_GL", {})
    monkeypatch.delenv("TVIC_NO_GL", raising=False)
    assert R.gl_available() is False and "import of mujoco" in R._GL["why"]
