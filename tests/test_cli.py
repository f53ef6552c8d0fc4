"""The CLI (cli.py, docs/design.md §4.1): exit codes, messages, no tracebacks, argument plumbing."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import types
from pathlib import Path

import pytest

from pdnsm_rs import cli
from pdnsm_rs.errors import DeckError, InstabilityError, InterruptedError

DECKS = Path(__file__).resolve().parent / "decks"
BAD = sorted((DECKS / "bad").glob("*.toml"))
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def pdnsm(*args: str, env=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pdnsm_rs", *args],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )


def expected_key(path: Path) -> str:
    return re.search(r"^# expect: (.+)$", path.read_text(), re.M).group(1).strip()


#: The fast tier validates one bad deck of each kind (the file name's prefix: missing_, range_,
#: enum_, ...) through the command; the full tier every one. Every bad deck is checked in process by
#: tests/test_deck.py in both tiers.
FIRST_OF_KIND = {p.stem.split("_")[0]: p for p in reversed(BAD)}


@pytest.mark.parametrize("path", [
    pytest.param(p, id=p.stem, marks=() if p in FIRST_OF_KIND.values() else pytest.mark.full) for p in BAD
])
def test_validate_bad_deck_subprocess(path: Path):
    r = pdnsm("validate", str(path))
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert expected_key(path) in r.stderr
    assert str(path) in r.stderr
    assert "Traceback" not in r.stderr + r.stdout


@pytest.mark.parametrize("name", ["case1", "case2", "case3"])
def test_validate_examples_subprocess(name: str):
    r = pdnsm("validate", str(EXAMPLES / f"{name}.toml"))
    assert r.returncode == 0, r.stderr
    assert "OK" in r.stdout and "76 Q4 elements" in r.stdout and "method nsm" in r.stdout


def test_help_texts():
    r = pdnsm("--help")
    assert r.returncode == 0
    for cmd in ("run", "validate", "plot", "bench"):
        assert cmd in r.stdout
    r = pdnsm("run", "--help")
    assert r.returncode == 0 and "--method" in r.stdout and "--threads" in r.stdout


def test_usage_error_exit_2(capsys):
    assert cli.main(["frobnicate"]) == 2
    assert cli.main([]) == 2
    assert cli.main(["bench", "--grid", "10by10"]) == 2
    assert cli.main(["run", str(EXAMPLES / "case1.toml"), "--threads", "0"]) == 2


def test_validate_with_method(capsys):
    assert cli.main(["validate", str(DECKS / "bad" / "refuse_poisson.toml")]) == 2
    assert cli.main(["validate", str(DECKS / "bad" / "refuse_poisson.toml"), "--method", "fe"]) == 0
    assert "method fe" in capsys.readouterr().out


class FakeRun(types.ModuleType):
    """Stands in for pdnsm_rs.run (written by the run engineer)."""

    def __init__(self, raise_=None, summary=None):
        super().__init__("pdnsm_rs.run")
        self.calls = []
        self.raise_ = raise_
        self.summary = summary if summary is not None else {"steps": 10, "final_load": 0.3}

    def run(self, deck, out=None, progress=True, threads=None):
        self.calls.append({"deck": deck, "out": out, "progress": progress, "threads": threads})
        if self.raise_ is not None:
            raise self.raise_
        return types.SimpleNamespace(summary=self.summary, out=out, history={})


def test_run_plumbing(monkeypatch, tmp_path, capsys):
    fake = FakeRun()
    monkeypatch.setitem(sys.modules, "pdnsm_rs.run", fake)
    deck = str(EXAMPLES / "case2.toml")
    assert cli.main(["run", deck, "--out", str(tmp_path / "o"), "--method", "fe", "--threads", "2"]) == 0
    c = fake.calls[-1]
    assert c["out"] == tmp_path / "o" and c["threads"] == 2 and c["progress"] is True
    assert c["deck"].method == "fe"
    assert cli.main(["run", deck, "--quiet"]) == 0
    c = fake.calls[-1]
    assert c["out"] == Path("results/case2") and c["progress"] is False and c["threads"] is None
    assert c["deck"].method == "nsm"
    monkeypatch.chdir(tmp_path)
    (tmp_path / "d.toml").write_text((DECKS / "good" / "small.toml").read_text())
    assert cli.main(["run", "d.toml", "--quiet"]) == 0
    assert fake.calls[-1]["out"] == Path("results/d")  # no output.directory: results/<stem>


def test_run_prints_loads_rounded_with_their_unit(monkeypatch, tmp_path, capsys):
    summary = {"steps": 1200, "final_load": 1549.4099999999999, "elastic_limit_load": 1210.0000000000002,
               "ultimate_load": None, "failure_mode": "through_crack"}
    monkeypatch.setitem(sys.modules, "pdnsm_rs.run", FakeRun(summary=summary))
    assert cli.main(["run", str(EXAMPLES / "case2.toml"), "--out", str(tmp_path / "o")]) == 0
    out = capsys.readouterr().out
    assert (f"results in {tmp_path / 'o'} (steps = 1200, final_load = 1549.41 N, "
            "elastic_limit_load = 1210 N, failure_mode = through_crack)") in out
    assert "1549.4099999999999" not in out and "ultimate_load" not in out


def test_a_finished_sweep_run_prints_its_loads_rounded():
    from pdnsm_rs.summary import format_quantity
    from pdnsm_rs.sweep_table import echo_line

    row = {"run": "critical_stretch=8e-05", "status": "ok", "steps": 400, "elastic_limit_load": 1549.4099999999999,
           "final_load": 0.1 + 0.2, "ultimate_load": None}
    assert echo_line(row) == "critical_stretch=8e-05: ok, steps = 400, elastic_limit_load = 1549.41 N, final_load = 0.3 N"
    assert format_quantity("final_displacement", 1.2345678e-4) == "0.000123457 m"
    assert format_quantity("wall_time_s", 12.3456789) == "12.3457 s"
    assert format_quantity("failure_mode", "collapse") == "collapse"


@pytest.mark.parametrize(
    "exc,code",
    [
        (DeckError("d.toml: analysis.time_step: 1e-5 s is above the critical 8.7e-6 s"), 2),
        (InstabilityError("step 64: NaN"), 1),
        (InterruptedError("stopped"), 130),
        (KeyboardInterrupt(), 130),
        (RuntimeError("boom"), 1),
    ],
)
def test_run_exit_codes(monkeypatch, capsys, exc, code):
    monkeypatch.setitem(sys.modules, "pdnsm_rs.run", FakeRun(raise_=exc))
    monkeypatch.delenv("PDNSM_DEBUG", raising=False)
    assert cli.main(["run", str(EXAMPLES / "case1.toml"), "--quiet"]) == code
    err = capsys.readouterr().err
    assert "Traceback" not in err
    if code == 2:
        assert "analysis.time_step" in err


def test_debug_traceback(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "pdnsm_rs.run", FakeRun(raise_=RuntimeError("boom")))
    monkeypatch.setenv("PDNSM_DEBUG", "1")
    assert cli.main(["run", str(EXAMPLES / "case1.toml"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "boom" in err


def test_plot_and_bench(monkeypatch, tmp_path, capsys):
    plot = types.ModuleType("pdnsm_rs.plot")
    plot.plot_results = lambda d, x=None: [Path(d) / "load_displacement.png"]
    monkeypatch.setitem(sys.modules, "pdnsm_rs.plot", plot)
    assert cli.main(["plot", str(tmp_path)]) == 0
    assert "load_displacement.png" in capsys.readouterr().out
    assert cli.main(["plot", str(tmp_path / "nope")]) == 2

    calls = []

    def bench(nx, ny, steps, threads):
        calls.append((nx, ny, steps, threads))
        b = nx * ny * 14
        return {
            "particles": nx * ny,
            "bonds": b,
            "seconds_per_step": 0.5,
            "bond_updates_per_second": b * steps / (0.5 * steps),
            "threads": threads or 2,
        }

    mod = types.ModuleType("pdnsm_rs.bench")
    mod.bench = bench
    monkeypatch.setitem(sys.modules, "pdnsm_rs.bench", mod)
    assert cli.main(["bench", "--grid", "30x20", "--steps", "5", "--threads", "1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert calls[-1] == (30, 20, 5, 1) and data["particles"] == 600
    assert set(data) >= {"particles", "bonds", "seconds_per_step", "bond_updates_per_second", "threads"}
    assert cli.main(["bench"]) == 0
    assert "bond updates/s" in capsys.readouterr().out


def test_group_deck_runs_as_its_box_deck(tmp_path: Path, capsys):
    # a cantilever from a Gmsh 4.1 file whose support and load are named sets: validate, then a short
    # run, bitwise the same summary and history as the deck that selects the same nodes by boxes
    from meshfiles import msh41

    msh41(tmp_path / "cantilever.msh")
    base = (DECKS / "good" / "small.toml").read_text().split("[peridynamics]")[0]
    base = re.sub(r"\[mesh\]\nx = .*\ny = .*\n", '[mesh]\nfile = "cantilever.msh"\n', base)
    assert 'file = "cantilever.msh"' in base
    tail = '[analysis]\nmethod = "fe"\nmax_steps = 300\nrecord_every = 50\nstop_at = "max_steps"\n'
    tail += "[output]\nvtk = false\nplots = false\n"
    boxes = base.replace("box = [0.3, 0.1, 0.3, 0.1]", "box = [1.0, 0.1, 1.0, 0.1]") + tail
    groups = base.replace("box = [0.0, 0.0, 0.0, 0.2]", 'group = "fixed"').replace(
        "box = [0.3, 0.1, 0.3, 0.1]", 'group = "tip"'
    ) + tail
    out = {}
    for name, text in (("boxes", boxes), ("groups", groups)):
        (tmp_path / f"{name}.toml").write_text(text)
        assert cli.main(["validate", str(tmp_path / f"{name}.toml")]) == 0
        assert "15 nodes / 8 Q4 elements" in capsys.readouterr().out
        o = tmp_path / f"out_{name}"
        assert cli.main(["run", str(tmp_path / f"{name}.toml"), "--out", str(o), "--quiet"]) == 0
        out[name] = (json.loads((o / "summary.json").read_text()), (o / "history.csv").read_text())
    (sb, hb), (sg, hg) = out["boxes"], out["groups"]
    loads = [k for k in sb if k.endswith("_load")] + ["steps", "final_displacement"]
    assert sb["steps"] == 300 and sb["final_load"] > 0
    assert {k: sg[k] for k in loads} == {k: sb[k] for k in loads}
    assert hg == hb
