"""Results that are never lost or corrupted (issue 11, items 1-3).

Real processes and real signals where the behaviour depends on them (interrupts, concurrent
writers); in-process CLI calls for the rest. The expected outcomes are the rules of
tvic._io's docstring: a folder appears complete (manifest verified) or not at all, nothing is
overwritten without --overwrite, a bad location is refused before the run with exit 2.
"""
from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from tvic import _io
from tvic.cli import app
from tvic.errors import OutputError, ResultFileError, ResultLockedError
from tvic.study import StudyResult

SRC = Path(__file__).resolve().parent.parent / "src"
runner = CliRunner()

SHORT = """
[robot]
name = "planar2r"
[[controllers]]
type = "mrac"
[[controllers]]
type = "comparison"
[trajectory]
shape = "paper"
[stiffness]
shape = "paper"
[simulation]
horizon = 0.2
"""

# the Panda of examples/panda.toml over 60 s: several seconds per run on any engine (URDF
# dynamics through Pinocchio), long enough to be interrupted
LONG = (Path(__file__).resolve().parent.parent / "examples" / "panda.toml").read_text() \
    .replace("horizon = 4.0 ", "horizon = 60.0")
assert "horizon = 60.0" in LONG


def _cli(*args):
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    return res


def _scenario(tmp_path, text=SHORT, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _tvic(*args, cwd, **kw):
    env = dict(os.environ, PYTHONPATH=str(SRC), COLUMNS="200")
    return subprocess.Popen([sys.executable, "-m", "tvic", *map(str, args)], cwd=cwd, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


# --- 1. atomic folders, manifest ------------------------------------------------------

def test_result_folder_has_a_manifest_of_every_file(tmp_path):
    out = tmp_path / "r"
    assert _cli("simulate", _scenario(tmp_path), "--out", out, "-q").exit_code == 0
    man = json.loads((out / "manifest.json").read_text())
    on_disk = {p.relative_to(out).as_posix() for p in out.rglob("*")
               if p.is_file() and p.name != "manifest.json"}
    assert set(man["files"]) == on_disk
    assert {"signals.npz", "metrics.json", "scenario.toml", "runs.json", "report.md"} <= on_disk
    for rel, rec in man["files"].items():
        assert (out / rel).stat().st_size == rec["bytes"]
    assert man["status"] == "ok"
    # nothing left beside it: no staging folder, no lock
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r", "s.toml"]


def test_a_corrupt_or_truncated_result_is_refused_cleanly(tmp_path):
    out = tmp_path / "r"
    _cli("simulate", _scenario(tmp_path), "--out", out, "-q", "--no-figures")
    npz = out / "signals.npz"
    data = npz.read_bytes()
    npz.write_bytes(data[: len(data) // 2])  # what an interrupted plain write leaves
    with pytest.raises(ResultFileError, match="signals.npz changed"):
        StudyResult.load(out)
    res = _cli("plot", out)
    assert res.exit_code == 2 and "incomplete or corrupt" in res.output
    # without the manifest the truncated archive itself is still reported, not a traceback
    (out / "manifest.json").unlink()
    with pytest.raises(ResultFileError, match="not a readable tvic result"):
        StudyResult.load(out)
    assert _cli("plot", out).exit_code == 2


def test_study_save_api_is_atomic_and_refuses_a_filled_folder(tmp_path):
    from tvic.scenario import load_scenario

    study = load_scenario(_scenario(tmp_path)).run()
    d = study.save(tmp_path / "api", figures=False)
    assert StudyResult.load(d).metrics == study.metrics
    with pytest.raises(OutputError, match="--overwrite"):
        study.save(tmp_path / "api", figures=False)
    study.save(tmp_path / "api", figures=False, overwrite=True)
    _io.verify(tmp_path / "api")


# --- 2. nothing overwritten silently --------------------------------------------------

def test_each_run_gets_its_own_folder_and_latest_points_at_the_newest(tmp_path, monkeypatch):
    sc = _scenario(tmp_path)
    monkeypatch.chdir(tmp_path)
    for _ in range(2):
        assert _cli("simulate", sc, "-q", "--no-figures").exit_code == 0
    base = tmp_path / "results" / "runs" / "s"
    assert sorted(p.name for p in base.iterdir() if not p.name.startswith(".")) == \
        ["001", "002", "latest"]
    assert os.readlink(base / "latest") == "002"
    first = json.loads((base / "001" / "manifest.json").read_text())
    _io.verify(base / "001")  # the first run is untouched by the second
    assert first["scenario"] == "s"
    assert StudyResult.load(base / "latest").metrics == StudyResult.load(base / "002").metrics


def test_existing_result_needs_overwrite_and_then_no_old_file_remains(tmp_path):
    sc = _scenario(tmp_path)
    out = tmp_path / "r"
    assert _cli("simulate", sc, "--out", out, "-q").exit_code == 0
    assert (out / "figures").is_dir()
    (out / "notes.txt").write_text("mine")
    res = _cli("simulate", sc, "--out", out, "-q", "--no-figures")
    assert res.exit_code == 2 and "--overwrite" in res.output and "--out" in res.output
    assert (out / "figures").is_dir()  # refused before anything was written
    res = _cli("simulate", sc, "--out", out, "-q", "--no-figures", "--overwrite")
    assert res.exit_code == 0, res.output
    assert not (out / "figures").exists() and not (out / "notes.txt").exists()
    _io.verify(out)


def test_overwrite_never_deletes_a_folder_that_is_not_a_result(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    res = _cli("simulate", _scenario(tmp_path), "--out", out, "--overwrite", "-q")
    assert res.exit_code == 2 and "not a tvic result" in res.output
    assert (out / "thesis.tex").read_text() == "precious"


def test_reproduction_survives_a_later_simulate(tmp_path, monkeypatch):
    """`make demo` writes results/paper; `tvic simulate` of the paper's scenario (named
    "paper") writes its own run folders under results/runs and leaves it alone."""
    rep = tmp_path / "results" / "paper"
    rep.mkdir(parents=True)
    (rep / "metrics.json").write_text("{}")
    (rep / "runs.json").write_text("{}")  # a result of the old layout, no manifest
    monkeypatch.chdir(tmp_path)
    sc = tmp_path / "paper.toml"
    sc.write_text(SHORT.replace("[robot]", "[scenario]\nname = \"paper\"\n[robot]", 1))
    res = _cli("simulate", sc, "-q", "--no-figures")
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in rep.iterdir()) == ["metrics.json", "runs.json"]
    assert (tmp_path / "results" / "runs" / "paper" / "001" / "manifest.json").is_file()


# --- 3. the location is checked before the run ---------------------------------------

@pytest.mark.parametrize("case", ["file", "under_file", "nul", "loop"])
def test_bad_output_location_exit_2_before_the_run(tmp_path, case):
    f = tmp_path / "afile"
    f.write_text("x")
    loop = tmp_path / "loop"
    os.symlink(loop, loop)
    out = {"file": f, "under_file": f / "sub" / "r", "nul": str(tmp_path / "a\x00b"),
           "loop": loop / "r"}[case]
    t0 = time.perf_counter()
    res = _cli("simulate", _scenario(tmp_path, LONG), "--out", out)
    assert res.exit_code == 2, res.output
    assert "--out" in res.output
    assert time.perf_counter() - t0 < 30  # refused before the ~minute-long run
    assert "Traceback" not in res.output


def test_no_space_is_refused_before_the_run(tmp_path, monkeypatch):
    import shutil

    real = shutil.disk_usage
    monkeypatch.setattr(shutil, "disk_usage",
                        lambda p: real(p)._replace(free=1000))
    res = _cli("simulate", _scenario(tmp_path), "--out", tmp_path / "r")
    assert res.exit_code == 2 and "MB free" in res.output and "--out" in res.output
    assert not (tmp_path / "r").exists()


def test_a_write_that_fails_after_the_run_keeps_the_results_in_a_named_folder(
        tmp_path, monkeypatch):
    real = _io.atomic_write
    calls = {"n": 0}

    def full_disk(path, data):
        calls["n"] += 1
        if calls["n"] == 2:  # the second file of the first attempt
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(path, data)

    monkeypatch.setattr(_io, "atomic_write", full_disk)

    res = _cli("simulate", _scenario(tmp_path), "--out", tmp_path / "r", "--no-figures")
    assert res.exit_code == 2, res.output
    assert "No space left" in res.output and "kept in" in res.output
    kept = Path(res.output.split("kept in '")[1].split("'")[0])
    try:
        assert not (tmp_path / "r").exists()
        study = StudyResult.load(kept)  # complete, manifest verified
        assert set(study.results) == {"mrac", "comparison"}
    finally:
        import shutil

        shutil.rmtree(kept)


def _mount(path: Path, opts: str) -> bool:
    path.mkdir(exist_ok=True)
    return subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)],
                          capture_output=True).returncode == 0


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to mount a small or read-only tmpfs")
@pytest.mark.parametrize("opts,expect", [("size=64k", "MB free"), ("ro,size=1m", "not writable")])
def test_real_full_disk_and_read_only_folder_exit_2_before_the_run(tmp_path, opts, expect):
    mnt = tmp_path / "mnt"
    if not _mount(mnt, opts):
        pytest.skip("mount not permitted here")
    try:
        p = _tvic("simulate", _scenario(tmp_path, LONG), "--out", mnt / "r", cwd=tmp_path)
        out, err = p.communicate(timeout=120)
        assert p.returncode == 2, err
        assert expect in err and "--out" in err and "Traceback" not in err
    finally:
        subprocess.run(["umount", str(mnt)])


# --- 1. locks: concurrent writers ----------------------------------------------------

def test_a_second_writer_of_a_locked_folder_is_refused(tmp_path):
    with _io.prepare(tmp_path / "r", "--out"):
        with pytest.raises(ResultLockedError):
            _io.prepare(tmp_path / "r", "--out")
        res = _cli("simulate", _scenario(tmp_path), "--out", tmp_path / "r", "-q")
        assert res.exit_code == 2 and "another tvic process" in res.output
    with _io.prepare(tmp_path / "r", "--out"):  # released: usable again
        pass


def test_two_real_processes_writing_one_folder(tmp_path):
    sc = _scenario(tmp_path, SHORT.replace("horizon = 0.2", "horizon = 2.0"))
    procs = [_tvic("simulate", sc, "--out", tmp_path / "r", "-q", "--no-precheck",
                   cwd=tmp_path) for _ in range(2)]
    outs = [p.communicate(timeout=300) for p in procs]
    codes = sorted(p.returncode for p in procs)
    assert codes == [0, 2], outs
    loser = outs[[p.returncode for p in procs].index(2)][1]
    assert "another tvic process" in loser or "--overwrite" in loser
    assert "Traceback" not in loser
    StudyResult.load(tmp_path / "r")


# --- 1. interrupts: real signals to a real process -----------------------------------

@pytest.mark.parametrize("sig,code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_interrupted_run_saves_what_it_computed(tmp_path, sig, code):
    # the same loops (the example as shipped, 4 s), compiled or loaded and cached on disk
    # first: with a cold cache the signal below would land while numba compiles, before the
    # run has computed anything
    warm = _scenario(tmp_path, LONG.replace("horizon = 60.0", "horizon = 4.0 "), "warm.toml")
    assert _cli("simulate", warm, "--out", tmp_path / "warm", "-q", "--no-precheck",
                "--no-figures").exit_code == 0
    sc = _scenario(tmp_path, LONG)
    out = tmp_path / "r"
    p = _tvic("simulate", sc, "--out", out, "--no-precheck", cwd=tmp_path)
    lock = tmp_path / ".r.lock"
    t0 = time.monotonic()
    while not lock.exists() and p.poll() is None and time.monotonic() - t0 < 120:
        time.sleep(0.05)
    assert lock.exists(), p.communicate()
    time.sleep(3.0)  # inside the first run (several seconds long)
    p.send_signal(sig)
    stdout, stderr = p.communicate(timeout=120)
    assert p.returncode == code, stderr
    lines = [ln for ln in stderr.splitlines() if "interrupted" in ln]
    assert len(lines) == 1 and str(out) in lines[0].replace("\n", ""), stderr
    assert "Traceback" not in stderr
    _io.verify(out)
    study = StudyResult.load(out)
    assert study.status == "interrupted"
    runs = json.loads((out / "runs.json").read_text())
    assert runs["__study__"]["status"] == "interrupted"
    # the compiled engine runs the Panda's 60 s in about 2 s, so the signal can land in the
    # first controller's run or in the second's: the runs before it are complete, the one it
    # hit and those after are "interrupted" (never started ones included)
    st = [runs["mrac"]["status"], runs["fixed"]["status"]]
    assert st in (["interrupted", "interrupted"], ["ok", "interrupted"]), st
    assert json.loads((out / "metrics.json").read_text())["status"] == "interrupted"
    hit = "mrac" if st[0] == "interrupted" else "fixed"
    if hit in study.results:  # the engine returns its partial run
        n = study[hit].n_samples
        assert 1 <= n < 60_001
        assert np.all(np.isfinite(study[hit].signals["q"]))
    assert _cli("plot", out, "-q").exit_code == 0


def test_leftovers_of_a_killed_writer_are_cleaned_and_an_old_result_restored(tmp_path):
    sc = _scenario(tmp_path)
    out = tmp_path / "r"
    assert _cli("simulate", sc, "--out", out, "-q", "--no-figures").exit_code == 0
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()  # a pid now unused
    # killed mid-overwrite: the old result moved aside, the new one half written
    os.rename(out, tmp_path / f".r.old-{dead}")
    (tmp_path / f".r.tmp-{dead}").mkdir()
    (tmp_path / f".r.tmp-{dead}" / "signals.npz").write_bytes(b"half")
    res = _cli("simulate", sc, "--out", out, "-q", "--no-figures")
    assert res.exit_code == 2 and "--overwrite" in res.output  # the old result is back
    assert not (tmp_path / f".r.tmp-{dead}").exists()
    assert not (tmp_path / f".r.old-{dead}").exists()
    _io.verify(out)  # the old result is back, complete
    assert StudyResult.load(out).labels == ["mrac", "comparison"]


def test_plot_of_a_reproduction_names_its_studies(tmp_path):
    root = tmp_path / "rep"
    (root / "as_written").mkdir(parents=True)
    _io.write_manifest(root / "as_written", {})
    _io.write_manifest(root, {"kind": "reproduction"})
    res = _cli("plot", root)
    assert res.exit_code == 2 and "is a reproduction" in res.output and "as_written" in res.output
