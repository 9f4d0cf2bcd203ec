"""Where a model spins, what the oracle would do (section 38): at every call of an evaluation decided
by the region rule, the oracle's answer at the call's pose (``oracle_pixel``'s, the on-policy corpus's
label) against the model's (a forward pixel f, TURN_LEFT L, TURN_RIGHT R, STOP S), over all calls and
over the calls inside a full circle in place (the 24th turn answer one way in a row and on: 24 turns of
15 degrees), and, where both turn, how often to the same side. With ``--model`` the evaluated model's
summed turn probability at each call's pose too (the region rule's score, the walked trajectory as its
history, as ``stuck_poses.py`` asks it), by the oracle's answer there, and the AUC by which it ranks
the poses where the oracle would walk below those where it would turn.

    OMP_NUM_THREADS=1 PYTHONPATH=.:scripts/research python scripts/research/spin_labels.py EVAL_FOLDER
        [EPISODES] [--model]

(``EPISODES``: the first N records only.) Calls answered from memory are in the records' answers as
the calls they repeat, so they count as often as the agent made them.
"""
import collections
import json
import re
import sys

import numpy as np
import pandas as pd

from read_runs import CODES  # this folder is on the path of a script run from it
from walked import prompt_at, walk

from g2p.agent import View
from g2p.config import stored_eval_config
from g2p.heldout import roc_auc
from g2p.policies import OraclePixel, build_policy
from g2p.records import open_split
from g2p.sim import SceneSimulators

ORACLE = {"LEFT": "L", "RIGHT": "R", "STOP": "S", "RGB": "f"}


def spinning(letters: str) -> list[bool]:
    """Per answer, whether it is the 24th or a later turn one way in a row."""
    inside = [False] * len(letters)
    for m in re.finditer("L{24,}|R{24,}", letters):
        for i in range(m.start() + 23, m.end()):
            inside[i] = True
    return inside


def main(out: str, limit: int | None, ask: bool) -> None:
    cfg = stored_eval_config(out)
    _, episodes = open_split(cfg.dataset.root, cfg.split, cfg.dataset.role, cfg.languages)
    sims = SceneSimulators(cfg.sim.name, cfg.dataset.scenes, cfg.sim.sim_config(cfg.dataset))
    oracle, table = OraclePixel("pixel"), collections.Counter()
    model = build_policy(cfg) if ask else None
    scored = []  # (part, the model's answer, the oracle's, P(TURN_LEFT) + P(TURN_RIGHT))
    records = pd.read_parquet(f"{out}/records.parquet")
    try:
        for r in records.head(limit).itertuples():
            answers = json.loads(r.answers)
            letters = "".join(CODES.get(t, "f") for _, t in answers)
            at = collections.defaultdict(list)  # step -> the indices of the answers given there
            for i, (step, _) in enumerate(answers):
                at[step].append(i)
            e = episodes[r.episode_id]
            sim = sims.get(e.scene_id)
            oracle.reset(e, sim)
            inside = spinning(letters)
            for t, obs, traj in walk(sim, r, keep_frames=ask):
                if t not in at:
                    continue
                said = ORACLE[oracle.canvas.region_of(oracle.coord(View(e, obs, traj, "pixel"))).name]
                for i in at[t]:
                    table[("spin" if inside[i] else "rest", letters[i], said)] += 1
                if model is not None:
                    sample = prompt_at(model, e, obs, traj)
                    p = np.exp(model.directive_logprobs([sample], model.prefilled([sample]))[0])
                    scored.append(("spin" if inside[at[t][0]] else "rest", letters[at[t][0]], said, float(p[0] + p[1])))
    finally:
        sims.close()
    print(f"{out}: {min(limit or len(records), len(records))} episodes")
    for part in ("all", "spin", "rest"):
        rows = {k: v for k, v in table.items() if part == "all" or k[0] == part}
        n = sum(rows.values())
        if not n:
            continue
        grid = pd.DataFrame(0, index=list("fLRS"), columns=list("fLRS"))
        for (_, answer, said), v in rows.items():
            grid.loc[answer, said] += v
        print(f"\n{part} calls ({n}): rows the model's answer, columns the oracle's, shares of the calls")
        print((grid / n).round(3).to_string())
        turned = grid.loc[["L", "R"], ["L", "R"]].to_numpy()
        both = turned.sum()
        if both:
            walks = grid.loc[["L", "R"], "f"].sum() / grid.loc[["L", "R"]].to_numpy().sum()
            print(f"where both turn ({both} calls), the same side at {(turned[0, 0] + turned[1, 1]) / both:.3f}; "
                  f"where the model turns, the oracle walks at {walks:.3f}")
    if scored:
        _turn_scores(pd.DataFrame(scored, columns=["part", "model", "oracle", "p_turn"]), model.turn_threshold)


def _turn_scores(s: pd.DataFrame, threshold: float) -> None:
    """The model's summed turn probability by the oracle's answer, and the AUC of walking against turning
    (``threshold``: the evaluation's pooled turn threshold, a turn where the summed probability reaches it)."""
    agree = ((s.p_turn >= threshold) == s.model.isin(["L", "R"])).mean()
    print(f"\nthe model asked again at {len(s)} call poses: its rule's turn/not-turn matches the record at {agree:.3f}")
    for part in ("spin", "rest"):
        d = s[s.part == part]
        if d.empty:
            continue
        q = d.groupby("oracle").p_turn.describe(percentiles=[0.1, 0.5, 0.9])[["count", "10%", "50%", "90%"]]
        walks, turns = d.p_turn[d.oracle == "f"].to_numpy(), d.p_turn[d.oracle.isin(["L", "R"])].to_numpy()
        a = roc_auc(np.r_[walks, turns], np.r_[np.zeros(len(walks), bool), np.ones(len(turns), bool)])  # NaN without both
        print(f"{part}: P(turn) by the oracle's answer\n{q.round(3).to_string()}\n"
              f"  AUC of P(turn), the oracle turning against walking: {a:.3f}")


if __name__ == "__main__":
    flags = [a for a in sys.argv[1:] if a.startswith("--")]
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    if len(args) not in (1, 2) or set(flags) - {"--model"}:
        sys.exit(__doc__)
    main(args[0], int(args[1]) if len(args) == 2 else None, "--model" in flags)
