"""Checkpoint and restart of a run (issue 7; docs/design.md §4.3 results directory).

A checkpoint is the complete state of a run at one master step, in one ``.npz`` file
(``<out>/checkpoint.npz``), written atomically (temporary file + :func:`os.replace`, so a SIGKILL
leaves either the previous checkpoint or the new one, never half of one):

- the core model's state (``_core.Model.state()``): master D^n, Ḋ^{n-1/2}, step n, time step in
  use, coupled critical step, external work, simulated time (Σ Δt), events and counters, and for
  every substructure (in model order) its element list and its PD body's state (displacements,
  ADR velocities, F and F_prev, ADR flags, broken bonds, pre-cut bonds for a consistency check);
- the run loop's state: whether the post-chunk work (crack-detection policy, record) of step n is
  done, the policy's attributes, the accumulated wall time, why the checkpoint was written;
- the results written so far (``ResultWriter``): history rows, per-record snapshots, ParaView
  entries, last record (so ``final_state.npz`` after an instability can fall back to it);
- ``meta``: format name and :data:`FORMAT_VERSION`, and :func:`deck_hash` of the deck's canonical
  content (plus the bytes of a mesh file).

``pdnsm run DECK --resume DIR`` rebuilds the model from the deck, re-creates the same
substructures, restores every state, re-opens the results directory with ``history.csv``
truncated to the checkpoint's rows and ``fields.pvd`` rewritten to its entries, and continues: the
results are bitwise those of a run in one go (tests/test_checkpoint.py). A deck whose hash differs
is refused with a :class:`DeckError` (exit 2).

The layout of the ``.npz`` (all arrays; ``meta`` is a 0-d JSON string)::

    meta                  {"format", "version", "deck_hash", "deck", "run": {...}, "model": {...},
                           "writer": {...}}
    model.displacements   (2M,) float64      model.velocities (2M,) float64
    sub.<k>.elements      (E_k,) int64       sub.<k>.u / v / f / f_prev (N_k, 2) float64
    sub.<k>.broken        (B_k, 2) int64     sub.<k>.precut (P_k, 2) int64
    sub.<k>.eq_log        (L_k, 2) int64     bonds broken since the equilibrium region's last
                                             factorisation, in order (empty under ADR)
    sub.<k>.eq_secant     (T_k, 2) int64     softening bonds with a secant term since that
    sub.<k>.eq_secant_k   (T_k,) float64     factorisation (in term order), their stiffness in
    sub.<k>.eq_secant_batches (·,) int64     the factor, the batches of their W columns (absent:
                                             none; docs/decisions.md "Softening bonds")
    sub.<k>.softened      (S_k, 2) int64     softening bonds stretched past s0 (bilinear law;
    sub.<k>.max_stretch   (S_k,) float64     empty for brittle bonds) and their largest stretch
    hist.<column>         (R,) history.csv columns (int64 counts, float64 otherwise)
    snap.x.<r>, snap.damage.<r>, snap.replaced.<r>   per-record snapshot arrays (snapshots.npz)
    last.<name>           the last record's pd_x, pd_u, pd_damage, fe_u
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np

from pdnsm_rs.errors import DeckError
from pdnsm_rs.output import HISTORY_COLUMNS, INT_COLUMNS, ResultWriter, atomic_write

__all__ = [
    "CHECKPOINT_NAME",
    "FORMAT_VERSION",
    "Checkpoint",
    "deck_hash",
    "load_checkpoint",
    "policy_state",
    "reopen_writer",
    "save_checkpoint",
    "to_resume",
    "writer_state",
]

#: File name of the checkpoint inside a results directory.
CHECKPOINT_NAME = "checkpoint.npz"
#: Version of the checkpoint layout; a checkpoint of another version is refused.
FORMAT_VERSION = 2  # 2: the model state carries the simulated time
_FORMAT = "pdnsm-checkpoint"
#: Deck keys that do not change the results (left out of the hash): where they go, how many threads.
_HASH_EXCLUDE = {"output": {"directory"}, "analysis": {"threads"}}
#: Deck keys in the hash only when the deck states them (keys newer than the hash).
_HASH_IF_STATED = {
    "material": ("plane",),
    "analysis": ("levels", "level_tolerance", "record_interval"),
    "crack_detection": ("strength_fraction",),
}


def deck_hash(deck) -> str:
    """SHA-256 of the deck's canonical content: the validated deck as sorted JSON, without
    ``output.directory`` and ``analysis.threads`` (which do not change the results), plus the
    bytes of ``mesh.file`` if the mesh comes from a file."""
    data = deck.model_dump(mode="json", exclude=_HASH_EXCLUDE)
    # Keys added after checkpoints existed count only when the deck states them, so that an old
    # deck's hash does not move (a self-sized deck's old checkpoint is refused by the core: it
    # has no level size).
    raw = getattr(deck, "_raw", {}) or {}
    for section, keys in _HASH_IF_STATED.items():
        stated = raw.get(section) if isinstance(raw.get(section), dict) else {}
        for k in keys:
            if k not in stated:
                data.get(section, {}).pop(k, None)
    # The criterion counts as it acts: the stated one, or the one its default resolves to with
    # crack detection on; off, it acts on nothing and counts as the old fixed default, so a deck
    # whose resolved criterion is the old default keeps its hash, and an adaptive softening deck
    # (now the stress criterion) refuses its old checkpoints.
    cd = deck.crack_detection
    data["crack_detection"]["criterion"] = deck.crack_criterion if cd.enabled else (cd.criterion or "max_principal_strain")
    h = hashlib.sha256()
    h.update(json.dumps(data, sort_keys=True, separators=(",", ":")).encode())
    mesh_file = getattr(deck.mesh, "file", None)
    if mesh_file:
        p = Path(mesh_file)
        if not p.is_absolute() and deck.base_dir is not None:
            p = Path(deck.base_dir) / p
        try:
            h.update(p.read_bytes())
        except OSError:
            h.update(b"<unreadable mesh file>")
    return h.hexdigest()


@dataclass
class Checkpoint:
    """A loaded checkpoint: ``model`` is the dict for ``_core.Model.restore``; ``run`` the loop's
    state; ``writer`` the results written so far (for :func:`reopen_writer`)."""

    path: Path
    version: int
    deck_hash: str
    deck: str
    model: dict[str, Any]
    run: dict[str, Any]
    writer: dict[str, Any] = field(default_factory=dict)

    @property
    def step(self) -> int:
        """Master step of the checkpoint."""
        return int(self.model["step"])


def writer_state(writer: ResultWriter) -> dict[str, Any]:
    """What :func:`reopen_writer` needs to continue ``writer``'s results directory
    (:meth:`ResultWriter.state`)."""
    return writer.state()


def save_checkpoint(
    out_dir: str | os.PathLike[str],
    *,
    deck_hash_: str,
    deck_source: str,
    model_state: dict[str, Any],
    run_state: dict[str, Any],
    writer: Optional[dict[str, Any]],
) -> Path:
    """Write ``<out_dir>/checkpoint.npz`` atomically (fsync'ed) and return its path."""
    arrays: dict[str, np.ndarray] = {}
    ms = dict(model_state)
    arrays["model.displacements"] = np.asarray(ms.pop("displacements"), dtype=np.float64)
    arrays["model.velocities"] = np.asarray(ms.pop("velocities"), dtype=np.float64)
    subs = ms.pop("substructures")
    sub_meta = []
    for k, s in enumerate(subs):
        arrays[f"sub.{k}.elements"] = np.asarray(s["elements"], dtype=np.int64)
        for key in ("u", "v", "f", "f_prev"):
            arrays[f"sub.{k}.{key}"] = np.asarray(s[key], dtype=np.float64).reshape(-1, 2)
        for key in ("broken", "precut", "eq_log", "softened"):
            arrays[f"sub.{k}.{key}"] = np.asarray(s[key], dtype=np.int64).reshape(-1, 2)
        arrays[f"sub.{k}.max_stretch"] = np.asarray(s["max_stretch"], dtype=np.float64)
        if "eq_secant" in s:  # a softening region's secant terms (only when it has some)
            arrays[f"sub.{k}.eq_secant"] = np.asarray(s["eq_secant"], dtype=np.int64).reshape(-1, 2)
            arrays[f"sub.{k}.eq_secant_k"] = np.asarray(s["eq_secant_k"], dtype=np.float64)
            arrays[f"sub.{k}.eq_secant_batches"] = np.asarray(s["eq_secant_batches"], dtype=np.int64)
        sub_meta.append({"started": bool(s["started"]), "damping": float(s["damping"])})
    ms["events"] = {k: (None if v is None else [int(v[0]), float(v[1])]) for k, v in ms["events"].items()}
    ms["substructures"] = sub_meta
    wmeta: dict[str, Any] = {}
    if writer is not None:
        cols = writer["columns"]
        for c in cols:
            arrays[f"hist.{c}"] = np.asarray(cols[c], dtype=np.int64 if c in INT_COLUMNS else np.float64)
        for r, (x, d, rep) in enumerate(zip(writer["snap_x"], writer["snap_damage"], writer["snap_replaced"])):
            arrays[f"snap.x.{r}"] = np.asarray(x)
            arrays[f"snap.damage.{r}"] = np.asarray(d)
            arrays[f"snap.replaced.{r}"] = np.asarray(rep)
        for name, a in writer["last"].items():
            arrays[f"last.{name}"] = np.asarray(a)
        wmeta = {
            "records": len(cols["step"]),
            "columns": list(cols),
            "pvd_entries": [[float(a), int(b), str(c)] for a, b, c in writer["pvd_entries"]],
            "last": sorted(writer["last"]),
        }
    meta = {
        "format": _FORMAT,
        "version": FORMAT_VERSION,
        "deck_hash": deck_hash_,
        "deck": str(deck_source),
        "run": run_state,
        "model": ms,
        "writer": wmeta,
    }
    arrays["meta"] = np.array(json.dumps(meta, sort_keys=True))
    path = Path(out_dir) / CHECKPOINT_NAME
    return atomic_write(path, lambda f: np.savez(f, **arrays), fsync=True)


def load_checkpoint(path: str | os.PathLike[str]) -> Checkpoint:
    """Read a checkpoint (a file, or a results directory holding ``checkpoint.npz``).

    Raises :class:`DeckError` if it is missing, unreadable, of another format or version."""
    p = Path(path)
    if p.is_dir():
        p = p / CHECKPOINT_NAME
    if not p.exists():
        raise DeckError(f"{p}: no checkpoint to resume from (set output.checkpoint_every, or interrupt a run)")
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        meta = json.loads(str(data["meta"]))
    except Exception as e:  # a truncated or foreign file: never a traceback
        raise DeckError(f"{p}: not a readable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
        raise DeckError(f"{p}: not a pdnsm checkpoint")
    if meta.get("version") != FORMAT_VERSION:
        raise DeckError(
            f"{p}: checkpoint format version {meta.get('version')}, this pdnsm-rs reads version "
            f"{FORMAT_VERSION}: rerun from the start"
        )
    try:
        ms = dict(meta["model"])
        ms["displacements"] = data["model.displacements"]
        ms["velocities"] = data["model.velocities"]
        ms["events"] = {k: (None if v is None else (int(v[0]), float(v[1]))) for k, v in ms["events"].items()}
        subs = []
        for k, sm in enumerate(meta["model"]["substructures"]):
            s = {"started": bool(sm["started"]), "damping": float(sm["damping"])}
            for key in ("elements", "u", "v", "f", "f_prev", "broken", "precut"):
                s[key] = np.ascontiguousarray(data[f"sub.{k}.{key}"])
            # absent in checkpoints of ADR-only and brittle-only versions
            for key in ("eq_log", "softened", "max_stretch", "eq_secant", "eq_secant_k", "eq_secant_batches"):
                if f"sub.{k}.{key}" in data:
                    s[key] = np.ascontiguousarray(data[f"sub.{k}.{key}"])
            subs.append(s)
        ms["substructures"] = subs
        wm = meta.get("writer") or {}
        writer: dict[str, Any] = {}
        if wm:
            r = int(wm["records"])
            writer = {
                "columns": {c: data[f"hist.{c}"].tolist() for c in wm.get("columns", HISTORY_COLUMNS)},
                "pvd_entries": [(float(a), int(b), str(c)) for a, b, c in wm["pvd_entries"]],
                "snap_x": [data[f"snap.x.{k}"] for k in range(r)],
                "snap_damage": [data[f"snap.damage.{k}"] for k in range(r)],
                "snap_replaced": [data[f"snap.replaced.{k}"] for k in range(r)],
                "last": {name: data[f"last.{name}"] for name in wm["last"]},
            }
            if any(len(v) != r for v in writer["columns"].values()):
                raise ValueError("history columns of unequal length")
    except (KeyError, ValueError, TypeError) as e:
        raise DeckError(f"{p}: incomplete checkpoint ({type(e).__name__}: {e})") from None
    return Checkpoint(
        path=p,
        version=int(meta["version"]),
        deck_hash=str(meta["deck_hash"]),
        deck=str(meta.get("deck", "")),
        model=ms,
        run=dict(meta.get("run") or {}),
        writer=writer,
    )


def to_resume(path: str | os.PathLike[str], deck, deck_hash_: str) -> Checkpoint:
    """The checkpoint at ``path`` to resume ``deck`` from (its :func:`deck_hash` ``deck_hash_``);
    DeckError for one of another deck or of a run that already stopped."""
    chk = load_checkpoint(path)
    if chk.deck_hash != deck_hash_:
        raise DeckError(
            f"{deck.source}: cannot resume from {chk.path}: the deck differs from the one that "
            f"wrote the checkpoint ({chk.deck or 'unknown deck'}; only output.directory and "
            f"analysis.threads may change); rerun from the start or restore the deck"
        )
    if chk.run.get("stopped"):
        raise DeckError(
            f"{chk.path}: nothing to resume: that run already stopped at step {chk.step} "
            f"(analysis.stop_at = {deck.analysis.stop_at!r})"
        )
    return chk


def policy_state(policy: Any) -> Optional[dict[str, Any]]:
    """The policy's attributes (plain values), for the checkpoint."""
    if policy is None:
        return None
    out: dict[str, Any] = {}
    for k, v in vars(policy).items():
        if v is None or isinstance(v, (bool, int, float, str)):
            out[k] = v
        elif isinstance(v, (np.integer, np.floating)):
            out[k] = v.item()
    return out


def reopen_writer(
    out_dir: str | os.PathLike[str],
    state: dict[str, Any],
    *,
    vtk: bool,
    fe_nodes: Any,
    fe_elements: Any,
    title: str,
    extra_columns: tuple[str, ...] = (),
) -> ResultWriter:
    """A :class:`ResultWriter` on ``out_dir`` continuing after the checkpoint's last record.

    ``history.csv`` is rewritten with the checkpoint's rows (later rows of the interrupted run are
    dropped), the ``.vtu`` files the checkpoint lists are kept (the others removed) and
    ``fields.pvd`` and ``snapshots.npz`` are rewritten to match. Stale summary/final files are
    removed by the writer. Safe to repeat after a crash in the middle.
    """
    out = Path(out_dir)
    fields = out / "fields"
    keep_dir = out / ".fields-resume"
    entries = [(float(a), int(b), str(c)) for a, b, c in state.get("pvd_entries", [])]
    keep = {Path(name).name for _, _, name in entries}
    if fields.is_dir():
        keep_dir.mkdir(exist_ok=True)
        for f in fields.iterdir():
            if f.name in keep and not (keep_dir / f.name).exists():
                os.replace(f, keep_dir / f.name)
    w = ResultWriter(
        out, vtk=vtk, fe_nodes=fe_nodes, fe_elements=fe_elements, title=title, extra_columns=extra_columns
    )
    if keep_dir.is_dir():
        if vtk:
            w.fields_dir.mkdir(exist_ok=True)
            for f in keep_dir.iterdir():
                os.replace(f, w.fields_dir / f.name)
        shutil.rmtree(keep_dir, ignore_errors=True)
    w.continue_from(state)
    return w
