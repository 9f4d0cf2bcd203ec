"""Real-format R2R-CE / RxR-CE files, written by hand from the published schemas, load with every
field mapped; degraded inputs are refused with one line naming file, episode and field."""
from __future__ import annotations

import numpy as np
import pytest

from g2p.data.episodes import (EpisodeFormatError, GroundTruth, build_vocab, encode, load_split, read_vocab,
                               vocab_dict, write_split)
from g2p.records import open_split, required_episodes
from g2p.sim import scene_path
from tests.vlnce_files import (R2R_CE_EPISODE, R2R_GT, R2R_WORDS, RXR_CE_EPISODE, RXR_GT, r2r_split, read_gz,
                               rxr_split, same_json)


def test_r2r_ce_file_maps_every_field(tmp_path):
    es = load_split(r2r_split(tmp_path))
    e, e2 = es["1"], es["2"]
    np.testing.assert_array_equal(e.start_position, [-16.267, 0.152, 0.710])
    np.testing.assert_array_equal(e.goal, [-12.337, 0.152, 4.686])
    assert e.reference_path.shape == (3, 3) and e.goal_radius == 3.0 and e.geodesic_distance == 6.425
    assert e.start_heading == pytest.approx(np.pi / 2, abs=1e-6)  # facing -x
    assert e2.start_heading == pytest.approx(np.pi / 2, abs=1e-6)  # -q is the same rotation
    assert es.vocab == R2R_WORDS  # word_list is the id list itself: <pad> 0, <unk> 1
    assert " ".join(es.vocab[t] for t in e.instruction.tokens if t) == "walk past the sofa and stop at the door ."
    assert [es.vocab[t] for t in e2.instruction.tokens if t][:2] == ["walk", "<unk>"]
    assert e.int_id and e.episode_id == "1" and e.instruction.language is None
    g = es.gt["1"]
    assert g.forward_steps == 3 and len(g.locations) == 4  # the start + one per forward step
    np.testing.assert_array_equal(g.locations[-1], [-16.95, 0.152, 0.96])
    assert es.reference("2").shape == (2, 3)


def test_r2r_ce_file_round_trips_byte_for_field(tmp_path):
    src = r2r_split(tmp_path / "in")
    es = load_split(src)
    out = write_split(tmp_path / "out", "val_unseen", es.episodes, es.gt, es.vocab)
    back = read_gz(out)
    assert same_json(back["episodes"], read_gz(src)["episodes"])  # every field as read
    assert [type(e["episode_id"]) for e in back["episodes"]] == [int, int]  # R2R-CE ids stay ints
    assert back["instruction_vocab"]["word_list"] == R2R_WORDS and back["instruction_vocab"]["UNK_INDEX"] == 1
    assert same_json(read_gz(out.with_name("val_unseen_gt.json.gz")), R2R_GT)


def test_rxr_ce_guide_file_keeps_every_instruction_field(tmp_path):
    es = load_split(rxr_split(tmp_path))
    e = es["12"]
    assert es.vocab is None and e.geodesic_distance is None and e.info == {"role": "guide"}
    assert e.start_heading == pytest.approx(0.0) and not e.int_id
    ins = e.instruction
    assert ins.language == "en-US" and ins.tokens == ()  # RxR word strings are not vocabulary ids
    assert ins.extra["instruction_id"] == "103" and ins.extra["annotator_id"] == "4"
    assert ins.extra["edit_distance"] == 0.0714
    assert np.isnan(ins.extra["timed_instruction"][1]["start_time"])
    assert ins.extra["instruction_tokens"][:2] == ["You", "are"]
    out = write_split(tmp_path / "out", "val_unseen", es.episodes, es.gt, None, role="guide")
    assert same_json(read_gz(out)["episodes"], read_gz(rxr_split(tmp_path / "again"))["episodes"])  # lossless
    assert scene_path("/mp3d_root", e.scene_id) == scene_path("/mp3d_root", "mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb")
    assert str(scene_path("/mp3d_root", e.scene_id)) == "/mp3d_root/mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb"


def test_language_subsets_and_their_counts(tmp_path):
    f = rxr_split(tmp_path)
    us = load_split(f, languages=["en-US"])
    assert [e.episode_id for e in us.episodes] == ["12"] and us.file_episodes == 3 and us.languages == ("en-US",)
    english = load_split(f, languages=["en-US", "en-IN"])
    assert [e.episode_id for e in english.episodes] == ["12", "14"]
    # the subset of a whole file is its own count; a configured subset count wins; a short file is named
    assert required_episodes({"val_unseen": 3}, "val_unseen", us) == (1, None)
    assert required_episodes({"val_unseen": 3, "val_unseen/en-US": 2}, "val_unseen", us)[0] == 2
    n, why = required_episodes({"val_unseen": 3669}, "val_unseen", us)
    assert n == 1 and "holds 3 episodes, the benchmark 3669" in why
    assert required_episodes({"val_unseen": 3669}, "val_unseen", load_split(f)) == (
        3669, "the split file holds 3 episodes, the benchmark 3669")


@pytest.mark.parametrize("case, says", [
    ("empty", "field 'episodes' is empty"),
    ("gt_lacks_episode", "episode 14: missing"),
    ("rxr_without_language", "episode 12: field 'instruction.language' is missing"),
    ("filter_matches_nothing", "languages=['te-IN'] matches none of its 3 episodes"),
    ("filter_on_r2r", "this is an R2R-CE file"),
    ("gt_one_location_per_action", "episode 12: field 'locations' holds 4 points"),
    ("gt_forward_steps_disagree", "field 'forward_steps' is 2"),
    ("token_outside_vocab", "episode 1: field 'instruction.instruction_tokens' must index into"),
])
def test_degraded_inputs_are_one_line_errors(tmp_path, case, says):
    languages = None
    if case == "empty":
        f = rxr_split(tmp_path, episodes=())
    elif case == "gt_lacks_episode":
        f = rxr_split(tmp_path, gt={k: v for k, v in RXR_GT.items() if k != "14"})
    elif case == "rxr_without_language":
        ins = {k: v for k, v in RXR_CE_EPISODE["instruction"].items() if k != "language"}
        f = rxr_split(tmp_path, episodes=({**RXR_CE_EPISODE, "instruction": ins},))
    elif case == "filter_matches_nothing":
        f, languages = rxr_split(tmp_path), ["te-IN"]
    elif case == "filter_on_r2r":
        f, languages = r2r_split(tmp_path), ["en-US"]
    elif case == "gt_one_location_per_action":  # the old embedded layout: a point per action
        f = rxr_split(tmp_path, gt={**RXR_GT, "12": {"actions": [3, 3, 1, 0], "forward_steps": 1,
                                                      "locations": [[2.5, -1.3, 4.0]] * 3 + [[2.5, -1.3, 3.75]]}})
    elif case == "gt_forward_steps_disagree":
        f = rxr_split(tmp_path, gt={**RXR_GT, "13": {**RXR_GT["13"], "forward_steps": 2}})
    else:
        f = r2r_split(tmp_path, episodes=({**R2R_CE_EPISODE, "instruction": {
            "instruction_text": "go", "instruction_tokens": [len(R2R_WORDS)]}},))
    with pytest.raises(EpisodeFormatError) as err:
        load_split(f, languages=languages)
    msg = str(err.value)
    assert says in msg and "\n" not in msg and str(f.parent) in msg


def test_evaluation_refuses_a_split_without_gt(tmp_path):
    r2r_split(tmp_path, gt=None)
    with pytest.raises(FileNotFoundError, match="no _gt file next to it"):
        open_split(tmp_path, "val_unseen")
    es = load_split(tmp_path / "val_unseen" / "val_unseen.json.gz")
    with pytest.raises(EpisodeFormatError, match="episode 1: no gt rollout"):
        es.reference("1")  # never a quiet fallback to reference_path


def test_vocab_layout_matches_habitat_vocabdict():
    vocab = build_vocab(["Walk past the sofa.", "Stop at the door"])
    assert vocab[:2] == ["<pad>", "<unk>"] and all(w == w.lower() for w in vocab)
    d = vocab_dict(vocab)
    assert d["word_list"] == vocab and d["stoi"]["<unk>"] == d["UNK_INDEX"] == 1 and d["PAD_INDEX"] == 0
    # habitat's VocabDict(word_list=...) prepends <unk> when a list lacks it: ids shift by one
    assert read_vocab(d["word_list"]) == vocab
    assert read_vocab(vocab[2:]) == ["<unk>", *vocab[2:]]
    ids = encode("walk past the dragon", {w: i for i, w in enumerate(vocab)}, length=6)
    assert [vocab[i] for i in ids[:4]] == ["walk", "past", "the", "<unk>"] and ids[4:] == [0, 0]


def test_ground_truth_from_a_rollout_keeps_forward_positions_only():
    actions = np.array([1, 2, 2, 1, 3, 0])
    poses = np.arange(18, dtype=float).reshape(6, 3)  # poses[i]: before actions[i]
    g = GroundTruth.from_poses(actions, poses)
    np.testing.assert_array_equal(g.locations, poses[[0, 1, 4]])  # start, after the 1st and the 2nd forward
    with pytest.raises(ValueError, match="start plus one per forward step"):
        GroundTruth(actions, poses)

