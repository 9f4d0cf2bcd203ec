"""VLN-CE episode files: R2R-CE and RxR-CE formats, one validating loader for both.

The formats are habitat-lab's VLN datasets as VLN-CE (Krantz et al. 2020) publishes them,
which the paper evaluates on (Sec. 4.1, App. C):

* R2R-CE: ``{split}/{split}.json.gz`` = ``{"episodes": [...], "instruction_vocab": {...}}``;
  each episode has ``episode_id`` (an int), ``trajectory_id``, ``scene_id``,
  ``start_position`` ``[x, y, z]``, ``start_rotation`` (quaternion ``[x, y, z, w]``), ``info
  {"geodesic_distance"}``, ``goals [{"position", "radius"}]`` (radius 3.0),
  ``reference_path [[x, y, z], ...]`` and ``instruction {"instruction_text",
  "instruction_tokens"}``. ``instruction_vocab.word_list`` is lower case and starts with
  ``<pad>`` (0) and ``<unk>`` (1); the tokens index into it (habitat's ``VocabDict``, which
  VLN-CE builds from ``word_list`` alone and which prepends ``<unk>`` to a list without one).
* RxR-CE: ``{split}/{split}_{role}.json.gz`` (role ``guide`` / ``follower``), no vocabulary;
  ``info`` may hold only ``{"role": "guide"}`` (no geodesic distance: metrics use the
  simulator's); the instruction carries ``instruction_id``, ``language`` (``en-US``,
  ``en-IN``, ``hi-IN``, ``te-IN``), ``annotator_id``, ``edit_distance`` and
  ``timed_instruction`` (whose timestamps may be NaN), kept here without loss.
* ``{stem}_gt.json.gz`` maps ``str(episode_id)`` to ``{"actions", "forward_steps",
  "locations"}``: the shortest-path follower's actions and its positions, ``locations`` =
  the start plus one point per forward step (``len == forward_steps + 1``), the reference
  nDTW is scored against.

Episode ids are strings here (R2R-CE stores ints, RxR-CE strings; gt files key both as
strings). Every validation error names the file, the episode and the field, and nothing
degrades silently: an empty split, a ``_gt`` file that lacks an episode, an RxR episode
without a language, a language filter that matches nothing are all errors.
"""
from __future__ import annotations

import gzip
import json
import re
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from g2p.geometry import quaternion_to_heading
from g2p.metrics import SUCCESS_DISTANCE_M
from g2p.store import atomic_write

TOKENS_LENGTH = 200  # R2R-CE pads instruction_tokens to 200
PAD, UNK = "<pad>", "<unk>"  # habitat VocabDict's PAD_TOKEN / UNK_TOKEN
FORWARD = 1  # habitat action id of move_forward


class EpisodeFormatError(ValueError):
    """A malformed episode file: the message names the file, the episode and the field."""


@dataclass(frozen=True)
class Instruction:
    text: str
    tokens: tuple[int, ...] = ()  # R2R-CE vocabulary ids; empty for RxR-CE
    extra: dict[str, Any] = field(default_factory=dict)  # every other instruction field, as read (RxR-CE's)

    @property
    def language(self) -> str | None:
        """The RxR-CE language (``en-US``, ...); None for R2R-CE, which has one language."""
        lang = self.extra.get("language")
        return None if lang is None else str(lang)


@dataclass(frozen=True)
class Episode:
    episode_id: str
    trajectory_id: int | str
    scene_id: str
    start_position: np.ndarray  # (3,)
    start_rotation: tuple[float, float, float, float]  # habitat quaternion [x, y, z, w], stored as read
    goal: np.ndarray  # (3,)
    goal_radius: float
    reference_path: np.ndarray  # (R, 3)
    instruction: Instruction
    geodesic_distance: float | None  # info.geodesic_distance (R2R-CE); None where the file has none (RxR-CE)
    info: dict[str, Any] = field(default_factory=dict)  # the rest of ``info`` as read (RxR-CE: role)
    int_id: bool = False  # the file stores episode_id as an int (R2R-CE); written back the same way

    @property
    def start_heading(self) -> float:
        """Radians about +y, 0 faces -z, left positive."""
        return quaternion_to_heading(self.start_rotation)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Episode):
            return NotImplemented
        return all(
            np.array_equal(a, b) if isinstance(a, np.ndarray) else _json(a) == _json(b)
            for a, b in zip(self._fields(), other._fields())
        )

    def _fields(self) -> tuple:
        return (self.episode_id, self.trajectory_id, self.scene_id, self.start_position, self.start_rotation,
                self.goal, self.goal_radius, self.reference_path, self.instruction.text, self.instruction.tokens,
                self.instruction.extra, self.geodesic_distance, self.info, self.int_id)


def _json(x: Any) -> str:
    """A comparable form in which NaN equals NaN (RxR timed_instruction timestamps)."""
    return json.dumps(x, sort_keys=True, default=str)


@dataclass(frozen=True)
class GroundTruth:
    """The follower's rollout of an episode as VLN-CE's ``_gt`` files store it: its actions
    (habitat ids, ending with STOP) and ``locations`` = the start, then the position after
    each forward step (``len(locations) == forward_steps + 1``)."""

    actions: np.ndarray  # (T,) int
    locations: np.ndarray  # (forward_steps + 1, 3)

    def __post_init__(self) -> None:
        if len(self.locations) != self.forward_steps + 1:
            raise ValueError(f"GroundTruth: {len(self.locations)} locations for {self.forward_steps} forward steps; "
                             f"VLN-CE's layout is the start plus one per forward step")

    @property
    def forward_steps(self) -> int:
        return int(np.sum(self.actions == FORWARD))

    @classmethod
    def from_poses(cls, actions: np.ndarray, positions: np.ndarray) -> "GroundTruth":
        """From a rollout whose ``positions[i]`` is the pose before ``actions[i]`` (last = STOP)."""
        actions = np.asarray(actions, dtype=np.int64)
        positions = np.asarray(positions, dtype=np.float64)
        after_forward = np.nonzero(actions == FORWARD)[0] + 1
        return cls(actions.copy(), np.concatenate([positions[:1], positions[after_forward]]))

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, GroundTruth) and np.array_equal(self.actions, other.actions)
                and np.array_equal(self.locations, other.locations))


@dataclass
class EpisodeSet:
    """One split of a dataset: its episodes (in file order, after a language filter), gt
    rollouts and vocabulary; ``file_episodes`` counts the file's episodes before the filter."""

    episodes: list[Episode]
    gt: dict[str, GroundTruth]
    vocab: list[str] | None  # R2R-CE word list (index = token id); None for RxR-CE
    source: str
    file_episodes: int = 0
    languages: tuple[str, ...] | None = None  # the filter applied (None: every episode)
    gt_source: str | None = None  # the _gt file read, None where there is none

    def __len__(self) -> int:
        return len(self.episodes)

    def __getitem__(self, episode_id: str) -> Episode:
        if episode_id not in self.by_id:
            raise KeyError(f"episode {episode_id!r} is not in {self.source}")
        return self.by_id[episode_id]

    @cached_property
    def by_id(self) -> dict[str, Episode]:
        return {e.episode_id: e for e in self.episodes}

    @property
    def ids(self) -> list[str]:
        return [e.episode_id for e in self.episodes]

    def reference(self, episode_id: str) -> np.ndarray:
        """The gt ``locations`` nDTW is scored against; an error (never a quiet substitute)
        when the split has no ``_gt`` file or it lacks the episode."""
        if episode_id not in self.gt:
            raise EpisodeFormatError(f"{self.gt_source or gt_path_of(self.source)}: episode "
                                     f"{episode_id}: no gt rollout (field 'locations'); nDTW needs it")
        return self.gt[episode_id].locations


# --- text -------------------------------------------------------------------------------------
_WORD = re.compile(r"[a-z0-9]+|[^\sa-z0-9]")


def words(text: str) -> list[str]:
    """R2R-style tokenisation: lower-case words and single punctuation marks."""
    return _WORD.findall(text.lower())


def build_vocab(texts) -> list[str]:
    """Word list ``[<pad>, <unk>, sorted lower-case words...]`` (R2R-CE: PAD_INDEX 0, UNK_INDEX 1)."""
    return [PAD, UNK] + sorted({w for t in texts for w in words(t)})


def encode(text: str, index: dict[str, int], length: int = TOKENS_LENGTH) -> list[int]:
    """Vocabulary ids of ``text`` (``index``: word -> id), UNK = 1, padded with 0 to ``length``."""
    ids = [index.get(w, 1) for w in words(text)][:length]
    return ids + [0] * (length - len(ids))


def vocab_dict(vocab: list[str]) -> dict[str, Any]:
    """habitat's ``VocabDict`` serialisation: ``word_list`` is the whole list, ``<pad>`` and
    ``<unk>`` first, so ``VocabDict(word_list=...)`` gives back the same ids."""
    if vocab[:2] != [PAD, UNK]:
        raise ValueError(f"a word list starts with {PAD!r}, {UNK!r} (ids 0 and 1); got {vocab[:2]}")
    stoi = {w: i for i, w in enumerate(vocab)}
    return {"word_list": list(vocab), "word2idx_dict": stoi, "itos": list(vocab), "stoi": stoi,
            "num_vocab": len(vocab), "UNK_INDEX": 1, "PAD_INDEX": 0}


def read_vocab(word_list: list[str]) -> list[str]:
    """The id -> word list habitat's ``VocabDict(word_list=...)`` builds (it prepends ``<unk>``
    to a list that lacks it, shifting every id by one; a tool reading the file sees that)."""
    return list(word_list) if UNK in word_list else [UNK, *word_list]


# --- writing ----------------------------------------------------------------------------------
def episode_record(e: Episode) -> dict[str, Any]:
    instruction: dict[str, Any] = {"instruction_text": e.instruction.text}
    if e.instruction.tokens:
        instruction["instruction_tokens"] = list(e.instruction.tokens)
    instruction.update(e.instruction.extra)
    info = dict(e.info)
    if e.geodesic_distance is not None:
        info["geodesic_distance"] = float(e.geodesic_distance)
    return {
        "episode_id": int(e.episode_id) if e.int_id else e.episode_id,
        "trajectory_id": e.trajectory_id,
        "scene_id": e.scene_id,
        "start_position": [float(v) for v in e.start_position],
        "start_rotation": list(e.start_rotation),
        "info": info,
        "goals": [{"position": [float(v) for v in e.goal], "radius": float(e.goal_radius)}],
        "reference_path": [[float(v) for v in p] for p in e.reference_path],
        "instruction": instruction,
    }


def write_json_gz(path: Path, payload: Any) -> None:
    """Atomic write (temp file + rename): a killed writer leaves the old file or the new one."""
    def write(tmp: Path) -> None:
        with open(tmp, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as f:  # mtime 0: same bytes
            f.write(json.dumps(payload).encode("utf-8"))

    atomic_write(path, write)


def write_split(root: Path, split: str, episodes: list[Episode], gt: dict[str, GroundTruth],
                vocab: list[str] | None, role: str | None = None) -> Path:
    """Write ``{split}/{split}[_{role}].json.gz`` and its ``_gt`` file; returns the episode file."""
    path = split_path(root, split, role)
    payload: dict[str, Any] = {"episodes": [episode_record(e) for e in episodes]}
    if vocab is not None:
        payload["instruction_vocab"] = vocab_dict(vocab)
    write_json_gz(path, payload)
    write_json_gz(gt_path_of(path), {
        eid: {"actions": [int(a) for a in g.actions], "forward_steps": g.forward_steps,
              "locations": [[float(v) for v in p] for p in g.locations]}
        for eid, g in gt.items()
    })
    return path


# --- reading ----------------------------------------------------------------------------------
def split_path(root: str | Path, split: str, role: str | None = None) -> Path:
    stem = split if role is None else f"{split}_{role}"
    return Path(root) / split / f"{stem}.json.gz"


def gt_path_of(split_file: str | Path) -> Path:
    """``{stem}_gt.json.gz`` next to ``{stem}.json.gz``."""
    p = Path(split_file)
    return p.with_name(p.name.replace(".json.gz", "_gt.json.gz"))


def find_split(root: str | Path, split: str, role: str | None = None) -> Path:
    """The episode file of ``split`` under ``root``; with ``role=None`` an RxR-CE split's single
    role file (``{split}_guide.json.gz``, say) is found by itself."""
    path = split_path(root, split, role)
    if path.exists() or role is not None:
        return path
    roles = sorted(p for p in (Path(root) / split).glob(f"{split}_*.json.gz") if not p.name.endswith("_gt.json.gz"))
    if len(roles) == 1:
        return roles[0]
    if roles:
        raise FileNotFoundError(f"{path.parent} holds several role files ({', '.join(p.name for p in roles)}); "
                                f"choose one with role=...")
    raise FileNotFoundError(f"episode file {path} does not exist; build the dataset first (python -m g2p.data)")


def load_split(path: str | Path, gt_path: str | Path | None = None,
               languages: tuple[str, ...] | list[str] | None = None) -> EpisodeSet:
    """Read and validate an R2R-CE or RxR-CE episode file (and its ``_gt`` file when present).

    ``gt_path`` defaults to the ``_gt`` file next to ``path``; a missing gt file gives an
    empty ``gt`` (:meth:`EpisodeSet.reference` then refuses), a gt file that lacks one of the
    episodes is an error. ``languages`` keeps only the RxR-CE episodes in those languages
    (``("en-US",)``); on an R2R-CE file, or when it matches nothing, it is an error.
    """
    path = Path(path)
    raw = _read_json_gz(path)
    if not isinstance(raw, dict) or not isinstance(raw.get("episodes"), list):
        raise EpisodeFormatError(f"{path}: expected an object with an 'episodes' list")
    if not raw["episodes"]:
        raise EpisodeFormatError(f"{path}: field 'episodes' is empty (a split holds at least one episode)")
    vocab = None
    if "instruction_vocab" in raw:
        v = raw["instruction_vocab"]
        words_ = v.get("word_list") if isinstance(v, dict) else None
        if not isinstance(words_, list) or not all(isinstance(w, str) for w in words_):
            raise EpisodeFormatError(f"{path}: field 'instruction_vocab.word_list' must be a list of words")
        vocab = read_vocab(words_)
    rxr = vocab is None  # R2R-CE files always carry instruction_vocab (VLN-CE reads it unconditionally)
    episodes, seen = [], set()
    for i, rec in enumerate(raw["episodes"]):
        e = _parse_episode(rec, path, i, vocab)
        if e.episode_id in seen:
            raise EpisodeFormatError(f"{path}: episode {e.episode_id}: duplicate episode_id")
        if rxr and e.instruction.language is None:
            raise EpisodeFormatError(f"{_where(path, e.episode_id, 'instruction.language')} is missing (RxR-CE "
                                     f"episodes name their language; none is assumed)")
        seen.add(e.episode_id)
        episodes.append(e)
    total = len(episodes)
    if languages is not None:
        languages = tuple(languages)
        if not rxr:
            raise EpisodeFormatError(f"{path}: languages={list(languages)} given, but this is an R2R-CE file "
                                     f"(one language, no 'instruction.language'); drop the filter")
        present = sorted({e.instruction.language for e in episodes})
        episodes = [e for e in episodes if e.instruction.language in languages]
        if not episodes:
            raise EpisodeFormatError(f"{path}: languages={list(languages)} matches none of its {total} episodes "
                                     f"(languages present: {present})")
    gt_file = Path(gt_path) if gt_path is not None else gt_path_of(path)
    gt = _load_gt(gt_file, [e.episode_id for e in episodes]) if gt_file.exists() else {}
    return EpisodeSet(episodes, gt, vocab, str(path), total, languages, str(gt_file) if gt_file.exists() else None)


def _read_json_gz(path: Path) -> Any:
    if not path.exists():
        raise FileNotFoundError(f"episode file {path} does not exist")
    try:
        with gzip.open(path, "rt", encoding="utf-8") as f:
            return json.load(f)
    except (OSError, EOFError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise EpisodeFormatError(f"{path}: not a gzipped JSON file ({e})") from None


def _where(path: Path, eid: Any, name: str) -> str:
    return f"{path}: episode {eid}: field {name!r}"


def _vector(value: Any, where: str, n: int = 3) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise EpisodeFormatError(f"{where} must be a list of {n} numbers, got {value!r:.80}") from None
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise EpisodeFormatError(f"{where} must be a list of {n} finite numbers, got {value!r:.80}")
    return a


def _parse_episode(rec: Any, path: Path, index: int, vocab: list[str] | None) -> Episode:
    if not isinstance(rec, dict):
        raise EpisodeFormatError(f"{path}: episode #{index}: expected an object, got {type(rec).__name__}")
    eid = rec.get("episode_id", f"#{index}")

    def need(name: str) -> Any:
        if name not in rec:
            raise EpisodeFormatError(f"{_where(path, eid, name)} is missing")
        return rec[name]

    if not isinstance(need("episode_id"), (int, str)) or isinstance(eid, bool):
        raise EpisodeFormatError(f"{_where(path, eid, 'episode_id')} must be an int or a string")
    scene_id = need("scene_id")
    if not isinstance(scene_id, str) or not scene_id:
        raise EpisodeFormatError(f"{_where(path, eid, 'scene_id')} must be a non-empty string")
    start = _vector(need("start_position"), _where(path, eid, "start_position"))
    q = _vector(need("start_rotation"), _where(path, eid, "start_rotation"), 4)
    if not abs(np.linalg.norm(q) - 1.0) < 1e-3:
        raise EpisodeFormatError(f"{_where(path, eid, 'start_rotation')} must be a unit quaternion [x, y, z, w]")
    goals = need("goals")
    if not isinstance(goals, list) or not goals or not isinstance(goals[0], dict):
        raise EpisodeFormatError(f"{_where(path, eid, 'goals')} must be a non-empty list of {{position, radius}}")
    goal = _vector(goals[0].get("position"), _where(path, eid, "goals[0].position"))
    radius = goals[0].get("radius", SUCCESS_DISTANCE_M)
    if not isinstance(radius, (int, float)) or not radius > 0:
        raise EpisodeFormatError(f"{_where(path, eid, 'goals[0].radius')} must be a positive number, got {radius!r}")
    ref = need("reference_path")
    try:
        ref_a = np.asarray(ref, dtype=np.float64)
    except (TypeError, ValueError):
        ref_a = np.zeros(0)
    if ref_a.ndim != 2 or ref_a.shape[1] != 3 or len(ref_a) < 2 or not np.all(np.isfinite(ref_a)):
        raise EpisodeFormatError(f"{_where(path, eid, 'reference_path')} must be a list of >= 2 [x, y, z] points")
    info = rec.get("info", {})
    if not isinstance(info, dict):
        raise EpisodeFormatError(f"{_where(path, eid, 'info')} must be an object")
    geo = info.get("geodesic_distance")
    if geo is not None and (not isinstance(geo, (int, float)) or not np.isfinite(geo) or geo < 0):
        raise EpisodeFormatError(f"{_where(path, eid, 'info.geodesic_distance')} must be a finite number >= 0, got {geo!r}")
    ins = need("instruction")
    if not isinstance(ins, dict) or not isinstance(ins.get("instruction_text"), str):
        raise EpisodeFormatError(f"{_where(path, eid, 'instruction.instruction_text')} must be a string")
    extra = {k: v for k, v in ins.items() if k != "instruction_text"}
    tokens = extra.get("instruction_tokens", [])
    if isinstance(tokens, list) and tokens and all(isinstance(t, str) for t in tokens):
        tokens = []  # RxR-CE may store the words themselves: not vocabulary ids (kept as read in extra)
    else:
        extra.pop("instruction_tokens", None)
        if not isinstance(tokens, list) or not all(isinstance(t, int) and not isinstance(t, bool) for t in tokens):
            raise EpisodeFormatError(f"{_where(path, eid, 'instruction.instruction_tokens')} must be a list of ints")
        if tokens and (vocab is None or not all(0 <= t < len(vocab) for t in tokens)):
            raise EpisodeFormatError(f"{_where(path, eid, 'instruction.instruction_tokens')} must index into "
                                     f"instruction_vocab.word_list ({0 if vocab is None else len(vocab)} words)")
    language = extra.get("language")
    if language is not None and not (isinstance(language, str) and language):
        raise EpisodeFormatError(f"{_where(path, eid, 'instruction.language')} must be a language tag such as "
                                 f"'en-US', got {language!r}")
    trajectory_id = need("trajectory_id")
    return Episode(
        episode_id=str(eid), trajectory_id=trajectory_id, scene_id=scene_id, start_position=start,
        start_rotation=tuple(float(v) for v in q), goal=goal, goal_radius=float(radius), reference_path=ref_a,
        instruction=Instruction(ins["instruction_text"], tuple(tokens), extra),
        geodesic_distance=None if geo is None else float(geo),
        info={k: v for k, v in info.items() if k != "geodesic_distance"}, int_id=isinstance(eid, int),
    )


def _load_gt(path: Path, wanted: list[str]) -> dict[str, GroundTruth]:
    raw = _read_json_gz(path)
    if not isinstance(raw, dict):
        raise EpisodeFormatError(f"{path}: expected an object keyed by episode_id")
    out = {}
    for eid in wanted:
        if eid not in raw:
            raise EpisodeFormatError(f"{path}: episode {eid}: missing (the gt file lacks an episode of its split; "
                                     f"nDTW would have no reference)")
        rec = raw[eid]
        if not isinstance(rec, dict):
            raise EpisodeFormatError(f"{path}: episode {eid}: expected {{actions, forward_steps, locations}}")
        try:
            actions = np.asarray(rec["actions"], dtype=np.int64)
            locations = np.asarray(rec["locations"], dtype=np.float64)
        except KeyError as k:
            raise EpisodeFormatError(f"{path}: episode {eid}: field {k.args[0]!r} is missing") from None
        except (TypeError, ValueError):
            raise EpisodeFormatError(f"{path}: episode {eid}: fields 'actions'/'locations' must be numeric lists") from None
        if actions.ndim != 1 or np.any((actions < 0) | (actions > 3)):
            raise EpisodeFormatError(f"{path}: episode {eid}: field 'actions' must be a list of action ids 0-3")
        if locations.ndim != 2 or locations.shape[1] != 3 or not np.all(np.isfinite(locations)):
            raise EpisodeFormatError(f"{path}: episode {eid}: field 'locations' must be a list of [x, y, z]")
        forward = int(np.sum(actions == FORWARD))
        if "forward_steps" in rec and rec["forward_steps"] != forward:
            raise EpisodeFormatError(f"{path}: episode {eid}: field 'forward_steps' is {rec['forward_steps']!r} "
                                     f"but 'actions' holds {forward} forward steps")
        if len(locations) != forward + 1:
            raise EpisodeFormatError(f"{path}: episode {eid}: field 'locations' holds {len(locations)} points; "
                                     f"VLN-CE's layout is the start plus one per forward step ({forward + 1})")
        out[eid] = GroundTruth(actions, locations)
    return out
