"""VLN-CE episode files written by hand from the published schemas (R2R_VLNCE_v1-3_preprocessed,
RxR_VLNCE_v0 guide files, their ``_gt`` files), with values whose mapping is checked by hand."""
from __future__ import annotations

import gzip
import json
from pathlib import Path


NAN = float("nan")

# R2R-CE: int ids, geodesic in info, tokens into a lower-case word_list that starts <pad>, <unk>
R2R_WORDS = ["<pad>", "<unk>", "the", "walk", "past", "sofa", "and", "stop", "at", "door", "."]
R2R_CE_EPISODE = {
    "episode_id": 1, "trajectory_id": 4, "scene_id": "mp3d/7y3sRwLe3Va/7y3sRwLe3Va.glb",
    "start_position": [-16.267, 0.152, 0.710],
    "start_rotation": [0, 0.7071068, 0, 0.7071068],  # +90 deg about +y: facing -x
    "info": {"geodesic_distance": 6.425},
    "goals": [{"position": [-12.337, 0.152, 4.686], "radius": 3.0}],
    "reference_path": [[-16.267, 0.152, 0.710], [-14.049, 0.152, 1.711], [-12.337, 0.152, 4.686]],
    "instruction": {"instruction_text": "Walk past the sofa and stop at the door.",
                    "instruction_tokens": [3, 4, 2, 5, 6, 7, 8, 2, 9, 10, 0, 0]},
}
R2R_CE_EPISODE_2 = {  # the same path's second instruction; start rotation written as -q
    **R2R_CE_EPISODE, "episode_id": 2,
    "start_rotation": [0, -0.7071068, 0, -0.7071068],
    "instruction": {"instruction_text": "Walk to the couch.", "instruction_tokens": [3, 1, 2, 1, 10, 0]},
}
# gt: F, L, F, F, STOP -> the start and one location per forward step (3 forward steps: 4 points)
R2R_GT = {
    "1": {"actions": [1, 2, 1, 1, 0], "forward_steps": 3,
          "locations": [[-16.267, 0.152, 0.710], [-16.517, 0.152, 0.710], [-16.7335, 0.152, 0.835],
                        [-16.95, 0.152, 0.96]]},
    "2": {"actions": [1, 0], "forward_steps": 1, "locations": [[-16.267, 0.152, 0.710], [-16.517, 0.152, 0.710]]},
}

# RxR-CE guide: string ids, info {"role"} only, all instruction fields, NaN word timestamps
RXR_CE_EPISODE = {
    "episode_id": "12", "trajectory_id": 7, "scene_id": "data/scene_datasets/mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb",
    "start_position": [2.5, -1.3, 4.0], "start_rotation": [0, 0, 0, 1],  # identity: facing -z
    "info": {"role": "guide"},
    "goals": [{"position": [6.0, -1.3, -2.0], "radius": 3.0}],
    "reference_path": [[2.5, -1.3, 4.0], [4.0, -1.3, 1.0], [6.0, -1.3, -2.0]],
    "instruction": {"instruction_id": "103", "instruction_text": "You are facing a bed. Turn around and exit.",
                    "language": "en-US", "annotator_id": "4", "edit_distance": 0.0714,
                    "timed_instruction": [{"start_time": 0.6, "end_time": 0.9, "word": "You"},
                                          {"start_time": NAN, "end_time": NAN, "word": "are"}],
                    "instruction_tokens": ["You", "are", "facing", "a", "bed", "."]},
}
RXR_CE_EPISODE_HI = {
    **RXR_CE_EPISODE, "episode_id": "13",
    "instruction": {**RXR_CE_EPISODE["instruction"], "instruction_id": "104", "language": "hi-IN",
                    "instruction_text": "आप एक बिस्तर का सामना कर रहे हैं।"},
}
RXR_CE_EPISODE_IN = {
    **RXR_CE_EPISODE, "episode_id": "14",
    "instruction": {**RXR_CE_EPISODE["instruction"], "instruction_id": "105", "language": "en-IN"},
}
RXR_GT = {eid: {"actions": [3, 3, 1, 0], "forward_steps": 1, "locations": [[2.5, -1.3, 4.0], [2.5, -1.3, 3.75]]}
          for eid in ("12", "13", "14")}


def write_gz(path: Path, payload) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with gzip.open(path, "wt") as f:
        json.dump(payload, f)  # NaN is written as JSON's NaN, as the published RxR-CE files hold it
    return path


def read_gz(path: Path):
    with gzip.open(path, "rt") as f:
        return json.load(f)


def r2r_split(root: Path, episodes=(R2R_CE_EPISODE, R2R_CE_EPISODE_2), gt=R2R_GT, split: str = "val_unseen") -> Path:
    vocab = {"word_list": R2R_WORDS, "word2idx_dict": {w: i for i, w in enumerate(R2R_WORDS)}, "itos": R2R_WORDS,
             "stoi": {w: i for i, w in enumerate(R2R_WORDS)}, "num_vocab": len(R2R_WORDS), "UNK_INDEX": 1,
             "PAD_INDEX": 0}
    f = write_gz(root / split / f"{split}.json.gz", {"episodes": list(episodes), "instruction_vocab": vocab})
    if gt is not None:
        write_gz(root / split / f"{split}_gt.json.gz", gt)
    return f


def rxr_split(root: Path, episodes=(RXR_CE_EPISODE, RXR_CE_EPISODE_HI, RXR_CE_EPISODE_IN), gt=RXR_GT,
              split: str = "val_unseen") -> Path:
    f = write_gz(root / split / f"{split}_guide.json.gz", {"episodes": list(episodes)})
    if gt is not None:
        write_gz(root / split / f"{split}_guide_gt.json.gz", gt)
    return f


def same_json(a, b) -> bool:
    """Equal as JSON values: numbers by value (0 == 0.0), NaN equal to NaN, keys and order kept."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same_json(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(same_json(x, y) for x, y in zip(a, b))
    numbers = (int, float)
    if isinstance(a, numbers) and isinstance(b, numbers) and not isinstance(a, bool) and not isinstance(b, bool):
        return a == b or (a != a and b != b)
    return type(a) is type(b) and a == b
