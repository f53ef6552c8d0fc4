"""Parameter studies (issue 16; pdnsm_rs.sweep, ``pdnsm sweep``): the values, the validation before
anything runs, the runs against the same runs made one by one (bitwise), the CSV and the figure read
back, a failing run among good ones, Ctrl-C and --resume.

The decks are case I reduced (tests/test_checkpoint.py's ``case1_text``: 3 N per step) with the
paper's ADR solver: the sweep is the same for every solver (it writes decks and runs them), and ADR
runs the reduced case I to its through-crack in ~1/6 of the time that the equilibrium solver spends
on its bond breakage. With ADR the first bonds break at step 1,074 (s0 = 6e-5), 1,221 and 1,345 (1e-4),
and the crack runs through at step 1,241, 1,473 and 1,697 for the three s0 of :data:`S0`.
"""

from __future__ import annotations

import csv
import importlib
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import pdnsm_rs
from pdnsm_rs.deck import parse_deck
from pdnsm_rs.errors import DeckError
from pdnsm_rs.output import read_history
from pdnsm_rs.sweep import parse_set, parse_values, plan, read_sweep, toml_text

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_checkpoint import case1_text, same_results  # noqa: E402

run_mod = importlib.import_module("pdnsm_rs.run")

S0 = (6e-5, 8e-5, 1e-4)


def pdnsm(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pdnsm_rs", *args], capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture()
def deck_file(tmp_path: Path) -> Path:
    p = tmp_path / "case1_small.toml"
    p.write_text(case1_text(max_steps=2000, vtk=False, checkpoint_every=0, solver="adr"))
    return p


# ---- values and keys ------------------------------------------------------------------------------


def test_values_are_read_as_toml_values():
    assert parse_values("k", "6e-5,8e-5,1e-4") == [6e-5, 8e-5, 1e-4]
    assert parse_values("k", "nsm, pdfem") == ["nsm", "pdfem"]  # bare words are strings
    assert parse_values("k", '"a,b",true,3') == ["a,b", True, 3]
    assert parse_values("k", "[0.0, 0.0, 0.1, 0.2],[0.0, 0.0, 0.15, 0.2]") == [
        [0.0, 0.0, 0.1, 0.2],
        [0.0, 0.0, 0.15, 0.2],
    ]
    sets = parse_set(["peridynamics.critical_stretch=6e-5,8e-5", "load[0].increment=0.03,0.3"])
    assert sets == {"peridynamics.critical_stretch": [6e-5, 8e-5], "load[0].increment": [0.03, 0.3]}


@pytest.mark.parametrize(
    "item,words",
    [
        ("peridynamics.critical_strech=1e-4", ["peridynamics.critical_strech", "unknown", "critical_stretch"]),
        ("peridynamics.critical_stretch=", ["peridynamics.critical_stretch", "no values"]),
        ("peridynamics.critical_stretch=1e-4,,2e-4", ["peridynamics.critical_stretch", "empty value"]),
        ("load.increment=0.3", ["load.increment", "index"]),
        ("analysis[0].method=nsm", ["analysis[0].method", "not an array"]),
        ("critical_stretch", ["critical_stretch", "KEY=V1"]),
    ],
)
def test_bad_set_items_name_the_key(item: str, words: list[str]):
    with pytest.raises(DeckError) as e:
        parse_set([item])
    for w in words:
        assert w in str(e.value)


def test_every_deck_is_validated_and_every_problem_named(deck_file: Path):
    deck = pdnsm_rs.load_deck(deck_file)
    with pytest.raises(DeckError) as e:
        plan(deck, {"peridynamics.critical_stretch": [8e-5, -1.0, "abc"], "load[3].increment": [1.0]})
    msg = str(e.value)
    assert "load[3].increment" in msg and "1 [[load]]" in msg
    with pytest.raises(DeckError) as e:
        plan(deck, {"peridynamics.critical_stretch": [8e-5, -1.0, "abc"]})
    lines = str(e.value).splitlines()
    assert len(lines) == 2, lines  # 8e-5 is fine; -1.0 and "abc" are each named
    assert all("peridynamics.critical_stretch" in ln and str(deck_file) in ln for ln in lines)
    assert "critical_stretch=-1.0" in lines[0] and "critical_stretch=abc" in lines[1]
    with pytest.raises(DeckError, match="an empty list"):
        plan(deck, {"peridynamics.critical_stretch": []})


def test_a_run_deck_reads_back_to_the_same_deck(deck_file: Path):
    deck = pdnsm_rs.load_deck(deck_file)
    runs = plan(deck, {"peridynamics.critical_stretch": [1e-4], "analysis.method": ["pdfem"]})
    (r,) = runs
    assert r.name == "critical_stretch=0.0001__method=pdfem"
    again = parse_deck(toml_text(r.raw), source="x")
    assert again.model_dump() == r.deck.model_dump()
    assert again.peridynamics.critical_stretch == 1e-4 and again.method == "pdfem"


@pytest.mark.parametrize(
    "sets,key",
    [
        (["peridynamics.critical_strech=6e-5,8e-5"], "peridynamics.critical_strech"),
        (["peridynamics.critical_stretch=6e-5,abc"], "peridynamics.critical_stretch"),
        (["analysis.max_steps=100,2.5"], "analysis.max_steps"),
        (["peridynamics.critical_stretch="], "peridynamics.critical_stretch"),
    ],
)
def test_cli_bad_input_exits_2_and_runs_nothing(tmp_path: Path, deck_file: Path, sets: list[str], key: str):
    out = tmp_path / "sweep"
    args = ["sweep", str(deck_file), "--out", str(out), "--quiet"]
    for s in sets:
        args += ["--set", s]
    r = pdnsm(*args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert key in r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    assert not out.exists(), "nothing may be started or written"


def test_an_unwritable_sweep_directory_exits_2(tmp_path: Path, deck_file: Path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    r = pdnsm("sweep", str(deck_file), "--set", "peridynamics.critical_stretch=8e-5", "--out", str(blocker / "s"))
    assert r.returncode == 2, r.stderr
    assert str(blocker / "s") in r.stderr and "Traceback" not in r.stderr


# ---- the sweep against the runs one by one ------------------------------------------------------


def test_sweep_equals_the_runs_made_one_by_one(tmp_path: Path, deck_file: Path):
    out = tmp_path / "sweep"
    values = ",".join(repr(s) for s in S0)
    r = pdnsm("sweep", str(deck_file), "--set", f"peridynamics.critical_stretch={values}", "--jobs", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    rows = read_sweep(out)
    assert [row["peridynamics.critical_stretch"] for row in rows] == list(S0)
    assert [row["status"] for row in rows] == ["ok"] * 3
    elastic = []
    for s0, row in zip(S0, rows):
        # the same run made by hand: the deck text with its s0 changed, on 2 threads
        one = tmp_path / f"one_{s0}.toml"
        one.write_text(deck_file.read_text().replace("critical_stretch = 8e-5", f"critical_stretch = {s0!r}"))
        ref = tmp_path / f"ref_{s0}"
        p = pdnsm("run", str(one), "--out", str(ref), "--threads", "2", "--quiet")
        assert p.returncode == 0, p.stderr
        run_dir = out / row["run"]
        a = json.loads((ref / "summary.json").read_text())
        b = json.loads((run_dir / "summary.json").read_text())
        assert b["threads"] == 1  # every sweep run has one thread
        for k in (*run_mod.EXECUTION_KEYS, "deck"):
            a.pop(k, None)
            b.pop(k, None)
        assert a == b
        same_results(ref, run_dir, ignore=("deck",))
        # the CSV holds the summary's numbers, read back
        for k in ("steps", "elastic_limit_load", "ultimate_load", "final_load", "failure_mode"):
            assert row[k] == a[k], k
        elastic.append(a["elastic_limit_load"])
    # the study means something: a larger critical stretch carries more load before it cracks
    assert elastic == sorted(elastic) and len(set(elastic)) == 3
    # the CSV's header and the figure
    with open(out / "sweep.csv", newline="") as f:
        header = next(csv.reader(f))
    assert header[:3] == ["run", "peridynamics.critical_stretch", "status"]
    import matplotlib.image as mpimg

    img = mpimg.imread(out / "sweep.png")
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 600
    assert float(np.std(img[..., :3])) > 0.01  # not a blank canvas
    assert "all 3 runs ok" in r.stdout


def test_python_api_returns_the_table(tmp_path: Path, deck_file: Path):
    out = tmp_path / "api"
    table = pdnsm_rs.sweep(
        str(deck_file),
        {"peridynamics.critical_stretch": [8e-5], "load[0].increment": [2.0, 3.0]},
        jobs=2,
        out=out,
        max_steps=300,
        progress=False,
    )
    rows = table.to_dict("records") if hasattr(table, "to_dict") else table
    assert [r["load[0].increment"] for r in rows] == [2.0, 3.0]
    assert all(r["status"] == "ok" and r["steps"] == 300 for r in rows)
    for r in rows:
        h = read_history(out / r["run"])
        inc = r["load[0].increment"]
        assert h["load"][-1] == pytest.approx(300 * inc, abs=1.01 * inc)  # the ramp of its own increment
        assert r["final_load"] == h["load"][-1]
    assert read_sweep(out) == [{k: r[k] for k in read_sweep(out)[0]} for r in rows]


def test_a_failing_run_does_not_stop_the_others(tmp_path: Path, deck_file: Path):
    out = tmp_path / "sweep"
    # 1e-4 s is above the coupled critical step (8.7e-6 s): that run fails when its model is built
    r = pdnsm(
        "sweep", str(deck_file), "--set", "analysis.time_step=5e-6,1e-4,4e-6", "--out", str(out),
        "--max-steps", "200", "--jobs", "2",
    )
    assert r.returncode == 1, r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("pdnsm sweep: 1 of 3 runs failed")
    rows = read_sweep(out)
    assert [row["status"] for row in rows] == ["ok", "failed", "ok"]
    assert rows[1]["exit_code"] == 2 and "time step" in rows[1]["error"].lower()
    assert rows[0]["steps"] == rows[2]["steps"] == 200
    assert "Traceback" not in r.stderr


# ---- Ctrl-C and --resume --------------------------------------------------------------------------


@pytest.mark.full
def test_ctrl_c_stops_every_run_cleanly_and_resume_finishes_them(tmp_path: Path):
    deck = tmp_path / "long.toml"
    deck.write_text(case1_text(max_steps=40_000, stop_at="max_steps", vtk=False, checkpoint_every=0, increment=0.03))
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "pdnsm_rs", "sweep", str(deck), "--set", "peridynamics.critical_stretch=8e-5,1e-4",
           "--jobs", "2", "--out", str(out), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    hists = [out / "critical_stretch=8e-05" / "history.csv", out / "critical_stretch=0.0001" / "history.csv"]
    t0 = time.time()
    while not all(h.exists() and len(h.read_text().splitlines()) >= 3 for h in hists):
        assert proc.poll() is None, proc.communicate()
        assert time.time() - t0 < 300
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    rows = read_sweep(out)
    assert [row["status"] for row in rows] == ["interrupted", "interrupted"]
    for h in hists:
        s = json.loads((h.parent / "summary.json").read_text())
        assert s["interrupted"] is True and (h.parent / "checkpoint.npz").exists()
        assert s["steps"] < 40_000
    # --resume continues both from their checkpoints
    cmd_resume = cmd[:-1] + ["--resume", "--quiet"]
    r = subprocess.run(cmd_resume, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    rows = read_sweep(out)
    assert [row["status"] for row in rows] == ["ok", "ok"]
    assert all(row["steps"] == 40_000 and row["resumed_from"] is not None for row in rows)
    # a second --resume has nothing left to do: every run is skipped, the table is the same
    r2 = subprocess.run(cmd_resume, capture_output=True, text=True, timeout=120)
    assert r2.returncode == 0, r2.stderr
    assert read_sweep(out) == rows
    # a resumed run equals the run in one go
    ref = tmp_path / "ref"
    one = deck.read_text().replace("critical_stretch = 8e-5", "critical_stretch = 0.0001")
    run_mod.run(parse_deck(one, source=str(deck)), out=ref, progress=False, threads=1)
    same_results(ref, out / "critical_stretch=0.0001", ignore=("deck",))


def test_resume_refuses_another_sweep_in_the_directory(tmp_path: Path, deck_file: Path):
    out = tmp_path / "sweep"
    r = pdnsm("sweep", str(deck_file), "--set", "peridynamics.critical_stretch=8e-5", "--out", str(out),
              "--max-steps", "100", "--quiet")
    assert r.returncode == 0, r.stderr
    r = pdnsm("sweep", str(deck_file), "--set", "peridynamics.critical_stretch=9e-5", "--out", str(out),
              "--max-steps", "100", "--resume", "--quiet")
    assert r.returncode == 2 and "another sweep" in r.stderr


def test_mpi_without_mpi4py_exits_2(tmp_path: Path, deck_file: Path):
    pytest.importorskip("pdnsm_rs")
    try:
        import mpi4py  # noqa: F401

        pytest.skip("mpi4py is installed")
    except ImportError:
        pass
    r = pdnsm("sweep", str(deck_file), "--set", "peridynamics.critical_stretch=8e-5", "--mpi",
              "--out", str(tmp_path / "s"))
    assert r.returncode == 2 and "mpi4py" in r.stderr and "Traceback" not in r.stderr


def test_a_run_under_an_mpi_launcher_runs_on_its_own(tmp_path: Path, deck_file: Path, monkeypatch):
    """A sweep started by an MPI launcher (``mpirun -n K pdnsm sweep --mpi``: its ranks carry the
    launcher's variables) runs each child without them (pdnsm_rs.mpi.without_launcher): a child
    that kept them would take itself for a rank of a K-rank launch and refuse to run on a build
    without MPI, or start MPI inside a rank."""
    monkeypatch.setenv("OMPI_COMM_WORLD_SIZE", "2")
    monkeypatch.setenv("PMIX_RANK", "1")
    from pdnsm_rs.mpi import without_launcher

    assert "OMPI_COMM_WORLD_SIZE" not in without_launcher(dict(__import__("os").environ))
    out = tmp_path / "launched"
    table = pdnsm_rs.sweep(str(deck_file), {"load[0].increment": [2.0]}, jobs=1, out=out, max_steps=50,
                           progress=False)
    rows = table.to_dict("records") if hasattr(table, "to_dict") else table
    assert [r["status"] for r in rows] == ["ok"], rows
