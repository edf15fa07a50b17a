"""Simulator checkpoints: the world after the last completed slot, so that a restarted simulator
continues the same world instead of drawing a new one.

Two files, written after every completed slot:

* ``<path>`` (``.npz``, no pickles): the ``WorldState`` arrays, each environment's RNG state, the
  coordinator's miss counter, the run id of the world (/wpmec/run: a resumed simulator keeps
  it; a checkpoint written before run ids has none, and resumes under a new one) and a
  fingerprint of the scenario. It is written to a temporary file
  and renamed over the old one (``os.replace`` is atomic), so a SIGKILL at any moment leaves
  either the previous or the new checkpoint, never half of one.
* ``<path>.slots.jsonl``: one JSON line of metrics per completed slot, appended, so the run's
  per-slot summary survives a restart without rewriting the whole history every slot. Lines
  past the checkpoint's slot (a crash between the append and the rename) are cut at resume.

Neither is fsynced: they survive a crash of the process (the page cache holds them), not a
crash of the machine.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from .config import WpmecConfig, to_dict
from .physics import WorldState

FORMAT = "wpmec-checkpoint-1"
_ARRAYS = tuple(f.name for f in fields(WorldState) if f.name != "slot")


class CheckpointError(ValueError):
    """A checkpoint that cannot be resumed from (damaged, another scenario); the message names
    the file and says what to do."""


@dataclass
class Checkpoint:
    state: WorldState
    rngs: list[np.random.Generator]
    deadline_misses: int
    slot_metrics: list[dict]
    run_id: str = ""


def scenario_fingerprint(cfg: WpmecConfig) -> str:
    return hashlib.sha256(json.dumps(to_dict(cfg), sort_keys=True).encode()).hexdigest()


def journal_path(path: str | os.PathLike) -> Path:
    return Path(f"{path}.slots.jsonl")


def remove_checkpoint(path: str | os.PathLike) -> None:
    """Forget a checkpoint (a new run in the same place starts a new world)."""
    for p in (Path(path), journal_path(path)):
        p.unlink(missing_ok=True)


class CheckpointWriter:
    """Appends each completed slot's metrics and replaces the checkpoint with the new world."""

    def __init__(self, path: str | os.PathLike, cfg: WpmecConfig, run_id: str = ""):
        self.path = Path(path)
        self.run_id = run_id
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.fingerprint = scenario_fingerprint(cfg)
        self._journal = journal_path(self.path).open("a", encoding="utf-8")

    def save(self, state: WorldState, rngs: list, deadline_misses: int, metrics: dict) -> None:
        self._journal.write(json.dumps(metrics) + "\n")
        self._journal.flush()
        meta = {"format": FORMAT, "slot": int(state.slot), "scenario": self.fingerprint,
                "deadline_misses": int(deadline_misses), "run_id": self.run_id,
                "rngs": [r.bit_generator.state for r in rngs]}
        buf = io.BytesIO()
        np.savez(buf, meta=np.array(json.dumps(meta)),
                 **{name: getattr(state, name) for name in _ARRAYS})
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_bytes(buf.getvalue())
        os.replace(tmp, self.path)

    def close(self) -> None:
        self._journal.close()


def load_checkpoint(path: str | os.PathLike, cfg: WpmecConfig) -> Checkpoint | None:
    """The checkpoint at ``path``, or None when there is none. Truncates the slot journal to
    the checkpoint's slot. CheckpointError for a damaged file or another scenario's."""
    path = Path(path)
    if not path.exists():
        return None
    where = f"checkpoint {path}"
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {name: np.array(z[name]) for name in _ARRAYS}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as exc:
        raise CheckpointError(f"{where} is damaged ({exc}); delete it to start a new world")
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"{where} is not a {FORMAT} file; delete it to start a new world")
    if meta.get("scenario") != scenario_fingerprint(cfg):
        raise CheckpointError(f"{where} was written for another scenario; delete it (or set "
                              "another sim.checkpoint) to start this one")
    try:
        slot, misses = int(meta["slot"]), int(meta["deadline_misses"])
        rngs = []
        for st in meta["rngs"]:
            r = np.random.default_rng()
            r.bit_generator.state = st
            rngs.append(r)
    except (TypeError, ValueError, KeyError) as exc:
        raise CheckpointError(f"{where}: bad content ({exc!r}); delete it to start a new world")
    state = WorldState(slot=slot, **arrays)
    if slot < 0 or len(rngs) != 1 or state.device_energy.shape != (1, cfg.world.num_devices) \
            or state.uav_energy.shape != (1, cfg.world.num_uavs):
        raise CheckpointError(f"{where} does not fit the scenario; delete it")
    run_id = meta.get("run_id")
    return Checkpoint(state=state, rngs=rngs, deadline_misses=misses,
                      slot_metrics=_read_journal(journal_path(path), slot, where),
                      run_id=run_id if isinstance(run_id, str) else "")


def read_slot_journal(path: str | os.PathLike) -> list[dict]:
    """Every slot's metrics in the journal of the checkpoint at ``path`` (a run's record)."""
    return [json.loads(line) for line in iter_slot_journal(path)]


def iter_slot_journal(path: str | os.PathLike) -> Iterator[str]:
    """The journal's lines (one JSON object per slot), read one at a time: a long run's
    journal is not loaded whole."""
    p = journal_path(path)
    if not p.exists():
        return
    with p.open(encoding="utf-8") as f:
        for line in f:
            line = line.strip()
            if line:
                yield line


def _read_journal(path: Path, slots: int, where: str) -> list[dict]:
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True) if path.exists() else []
    if len(lines) < slots:
        raise CheckpointError(f"{where}: its slot journal {path} has {len(lines)} of {slots} "
                              "slots; delete both to start a new world")
    try:
        out = [json.loads(line) for line in lines[:slots]]
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{where}: slot journal {path} is damaged ({exc}); delete both")
    if len(lines) > slots:   # slots appended after the last checkpoint: they will run again
        path.write_text("".join(lines[:slots]), encoding="utf-8")
    return out
