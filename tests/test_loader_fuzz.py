"""Hostile scenario files through the loader and the CLI (issue 11, item 6).

10,000 generated files (JSON and TOML, written to disk and read by ``load_scenario``): each
either loads into a valid Scenario or raises a ConfigError whose every line names a key; never
any other exception. A sample of them goes through the CLI (exit 0, 1 or 2 and never a
traceback), and a few through the real entry point in a subprocess.
"""
from __future__ import annotations

import atexit
import copy
import json
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from tests.test_scenario import _plausible, _scenarios
from tvic.cli import app
from tvic.errors import ConfigError
from tvic.scenario import Scenario, load_scenario
from tvic.scenario.messages import SECTIONS
from tvic.scenario.tomlw import dumps

SRC = Path(__file__).resolve().parent.parent / "src"
DIR = Path(tempfile.mkdtemp(prefix="tvic-fuzz-"))
atexit.register(shutil.rmtree, DIR, ignore_errors=True)
ALL = list(HealthCheck)

#: Values a hostile or careless file may hold anywhere.
HOSTILE = st.one_of(
    st.sampled_from([10**400, -10**400, 2**63, 5e-324, 1e308, -1e308, -0.0, math.nan,
                     math.inf, -math.inf, "a\x00b", "/etc/passwd", "../../outside.csv", "",
                     "x" * 5000, [], {}, [[[[[[1.0]]]]]], True, None, "paper", "mrac",
                     "desired", [1e13, 0.0], [0.0] * 70, {"shape": "step"}]),
    st.integers(), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12), st.lists(st.floats(allow_nan=True), max_size=4))


def _paths(x, prefix=()):
    """Every key path of a nested dict/list (leaves and inner nodes)."""
    if isinstance(x, dict):
        for k, v in x.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


def _set(raw, path, value):
    node = raw
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value


@st.composite
def hostile_files(draw):
    raw = copy.deepcopy(draw(st.one_of(_scenarios(), _plausible())))
    for _ in range(draw(st.integers(0, 3))):
        what = draw(st.integers(0, 9))
        paths = list(_paths(raw))
        if what == 0:  # a stray key or section
            raw[draw(st.sampled_from(list(SECTIONS) + ["robots", "x"]))] = \
                copy.deepcopy(draw(HOSTILE))
        elif what == 1 and paths:  # a key removed
            path = draw(st.sampled_from(paths))
            node = raw
            for k in path[:-1]:
                node = node[k]
            if isinstance(node, dict):
                node.pop(path[-1], None)
        elif paths:
            _set(raw, draw(st.sampled_from(paths)), copy.deepcopy(draw(HOSTILE)))
    fmt = draw(st.sampled_from(["json", "toml"]))
    return raw, fmt


def _write(raw, fmt, name="f") -> Path:
    if fmt == "toml" and isinstance(raw, dict):
        try:
            text = dumps(raw)
        except (ValueError, TypeError):  # nan, inf, None: not writable as TOML, use JSON
            fmt = "json"
    if fmt == "json":
        text = json.dumps(raw)  # NaN and Infinity tokens, integers of any size
    p = DIR / f"{name}.{fmt}"
    p.write_text(text, encoding="utf-8", errors="surrogatepass")
    return p


def _load(p):
    try:
        return load_scenario(p)
    except ConfigError as exc:
        assert exc.errors, "a ConfigError lists its problems"
        for e in exc.errors:
            assert isinstance(e, str) and ": " in e, e  # "key: what is wrong"
        return None


@settings(max_examples=10_000, deadline=None, derandomize=True, database=None,
          suppress_health_check=ALL)
@given(hostile_files())
def test_ten_thousand_hostile_files_give_config_error_or_valid_scenario(case):
    raw, fmt = case
    sc = _load(_write(raw, fmt))
    if sc is not None:
        assert isinstance(sc, Scenario)
        assert sc.sim["horizon"] > 0 and sc.sim["dt"] > 0
        assert sc.controllers and sc.n_dof >= 1


def _steps(p) -> float:
    sc = _load(p)
    return 0.0 if sc is None else sc.sim["horizon"] / sc.sim["dt"]


@settings(max_examples=150, deadline=None, derandomize=True, database=None,
          suppress_health_check=ALL)
@given(hostile_files())
def test_a_sample_through_the_cli_exits_0_1_or_2(case):
    raw, fmt = case
    p = _write(raw, fmt, "cli")
    assume(_steps(p) <= 2000)  # a valid but long run is not what this test is about
    out = DIR / "out"
    res = CliRunner().invoke(app, ["simulate", str(p), "-o", str(out), "-q", "--no-figures",
                                   "--overwrite"])
    assert res.exit_code in (0, 1, 2), res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    assert "Traceback" not in res.output


@settings(max_examples=8, deadline=None, derandomize=True, database=None,
          suppress_health_check=ALL)
@given(hostile_files())
def test_a_few_through_the_real_entry_point(case):
    raw, fmt = case
    p = _write(raw, fmt, "real")
    assume(_steps(p) <= 2000)
    r = subprocess.run([sys.executable, "-m", "tvic", "simulate", str(p), "-o",
                        str(DIR / "real-out"), "-q", "--no-figures", "--overwrite"],
                       capture_output=True, text=True, timeout=300,
                       env={"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin"})
    assert r.returncode in (0, 1, 2), r.stderr
    assert "Traceback" not in r.stderr
