"""Provenance of a stage's results (``provenance.json`` next to them): what produced them and
on what, so numbers are only compared with numbers made the same way.

A record holds the checkout (commit, dirty flag), package versions, the resolved config,
the device, the job (launcher, job id), and per stage: for evaluation the dataset identity
(name, version, split, role / language filter, file hashes, episode-id list hash and count),
the simulator settings (step, turn angle, HFOV, resolution, sensor height, sliding, follower,
success distance), the nDTW method
and the checkpoint hash; for training the corpus identity, seed and final checkpoint hash.
:func:`comparability` is the part two table rows must share to stand side by side.
"""
from __future__ import annotations

import hashlib
import json
import os
import platform
import socket
import sys
from dataclasses import asdict, is_dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from g2p.data.episodes import gt_path_of
from g2p.store import atomic_write, git_commit

PACKAGES = ("g2p", "torch", "transformers", "numpy", "hydra-core", "omegaconf", "submitit", "pandas", "numba",
            "scikit-fmm", "habitat-sim", "habitat-lab")
COMPARABLE = ("dataset", "dataset_version", "split", "role", "languages", "episode_ids_sha256", "episodes", "sim", "dtw")


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


WARM_JOB_ENV = "G2P_WARM_JOB"  # set by g2p.warm while a warm worker runs a task: its job id


def job_identity() -> dict:
    """The submitit job running this process (launcher, job id, host), or ``inline``."""
    import submitit

    if warm := os.environ.get(WARM_JOB_ENV):  # a task in a warm local worker (g2p.warm)
        return {"job_id": warm, "launcher": "local", "host": socket.gethostname(), "worker_pid": os.getpid()}
    try:
        env = submitit.JobEnvironment()
        return {"job_id": env.job_id, "launcher": type(env).__name__.replace("JobEnvironment", "").lower() or "local",
                "host": env.hostname}
    except RuntimeError:  # not inside a submitit job (a command line run, a test)
        return {"job_id": None, "launcher": "inline", "host": socket.gethostname()}


def cpu_model() -> str:
    """The processor's model name (``/proc/cpuinfo``; elsewhere what :mod:`platform` says)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment() -> dict:
    """Code, packages, machine and job of a stage. The device is the accelerator the stage's
    torch sees; a stage that never imported torch (an oracle or baseline evaluation) ran on
    the CPU, and importing torch just to say so would cost it ~4 s. The record also names the
    processor and, where torch is loaded, the instruction set its CPU kernels dispatch to
    (``cpu_isa``: AVX2, AVX512, ...): the same seed trained other weights on another processor
    (docs/cpu_instrument.md section 36), so two CPU trainings can be bit-identical only where
    these match (needed, not enough: capping the kernels at AVX2 did not recover that machine's)."""
    torch = sys.modules.get("torch")
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    commit = git_commit()
    gpu = torch is not None and torch.cuda.is_available()
    device = {"kind": torch.cuda.get_device_name(0) if gpu else "cpu", "count": torch.cuda.device_count() if gpu else 1,
              "cpu": cpu_model()}
    if torch is not None:
        device["cpu_isa"] = torch.backends.cpu.get_cpu_capability()
    return {"commit": commit.removesuffix("-dirty"), "dirty": commit.endswith("-dirty"), "python": sys.version.split()[0],
            "platform": platform.platform(), "packages": versions, "device": device, "job": job_identity()}


def dataset_identity(name: str, root: str | Path, split_file: str | Path, role: str | None, ids: list[str],
                     languages: tuple[str, ...] | None = None) -> dict:
    """Which episodes exactly: files and their hashes, the language subset, the episode-id
    list's hash and count."""
    split_file = Path(split_file)
    gt = gt_path_of(split_file)
    stamp = Path(root) / "dataset.json"  # embedded datasets: the generator's fingerprint is the version
    version = json.loads(stamp.read_text())["fingerprint"] if stamp.exists() else sha256_file(split_file)[:16]
    return {"dataset": name, "dataset_version": version, "split": split_file.parent.name, "role": role,
            "languages": None if languages is None else sorted(languages),
            "episodes_file": str(split_file), "episodes_sha256": sha256_file(split_file),
            "gt_sha256": sha256_file(gt) if gt.exists() else None,
            "episode_ids_sha256": hashlib.sha256("\n".join(sorted(ids)).encode()).hexdigest(), "episodes": len(ids)}


HASHES = "sha256.json"  # in a checkpoint folder: each file's hash with the size and mtime it was taken at


def checkpoint_identity(folder: str | Path) -> dict:
    """The checkpoint's weights and config as one hash. Each file's hash is kept in
    ``{folder}/sha256.json`` with its size and mtime, so the evaluation shards of one checkpoint
    hash it once (16 GB for the 8B preset), not once each; a file whose size or mtime moved is
    hashed again, and a folder that cannot be written to is hashed every time."""
    folder = Path(folder)
    files = [f for f in sorted(folder.glob("*.safetensors")) + [folder / "config.json"] if f.exists()]
    try:
        known = json.loads((folder / HASHES).read_text())
    except (OSError, ValueError):
        known = {}
    h, seen = hashlib.sha256(), {}
    for f in files:
        st = f.stat()
        entry = known.get(f.name)
        if not (isinstance(entry, dict) and entry.get("size") == st.st_size and entry.get("mtime_ns") == st.st_mtime_ns):
            entry = {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "sha256": sha256_file(f)}
        seen[f.name] = entry
        h.update(entry["sha256"].encode())
    if seen != known:
        try:
            atomic_write(folder / HASHES, lambda p: p.write_text(json.dumps(seen, indent=1)))
        except OSError:  # a read-only checkpoint (a shared model folder): hashed again next time
            pass
    return {"path": str(folder), "sha256": h.hexdigest()}


def write(out: str | Path, stage: str, config: Any, **identity) -> dict:
    """``{out}/provenance.json`` of one stage: the environment, the config and ``identity``."""
    record = {"stage": stage, **environment(), "config": asdict(config) if is_dataclass(config) else config, **identity}
    atomic_write(Path(out) / "provenance.json", lambda p: p.write_text(json.dumps(record, indent=1, default=str)))
    return record


def comparability(record: dict) -> dict:
    """The fields two evaluation rows must share to be tabulated together."""
    return {k: record.get(k) for k in COMPARABLE}


def describe_difference(a: dict, b: dict) -> str:
    """``"sim.turn_deg: 15.0 vs 30.0, split: ..."``: the comparability fields that differ."""
    def flat(d: dict, prefix: str = "") -> dict:
        out = {}
        for k, v in d.items():
            out.update(flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
        return out

    fa, fb = flat({k: a.get(k) for k in COMPARABLE}), flat({k: b.get(k) for k in COMPARABLE})
    return ", ".join(f"{k}: {fa.get(k)!r} vs {fb.get(k)!r}" for k in sorted(set(fa) | set(fb)) if fa.get(k) != fb.get(k))

