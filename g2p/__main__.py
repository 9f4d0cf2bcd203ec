"""``python -m g2p {status,resume,rescore,video,onpolicy}``: the state of the stored runs, relaunching
what is missing or failed, recomputing metrics from stored trajectories, episode videos, and a
corpus with a train-split evaluation's poses labelled by the oracle (DAgger, research).

    python -m g2p status [--runs runs]
    python -m g2p resume [--runs runs] [-- hydra/launcher=submitit_slurm ...]
    python -m g2p rescore [--runs runs | EVAL_FOLDER ...]
    python -m g2p video EVAL_FOLDER [EPISODE ...] [--videos N|failures|all] [--out FILE.mp4]
    python -m g2p onpolicy EVAL_FOLDER --base CORPUS --out DIR [--tag onpolicy] [--workers N] [--per-call N]
"""
from __future__ import annotations

import argparse
import subprocess
import sys
from collections import Counter
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m g2p", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    for name, text in (("status", "every experiment's stages: complete, running, failed (why), incomplete, missing"),
                       ("resume", "relaunch only what is missing or failed (extra args go to python -m experiments)"),
                       ("rescore", "recompute metrics and summaries from stored trajectories")):
        p = sub.add_parser(name, help=text)
        p.add_argument("--runs", type=Path, default=Path("runs"))
        if name == "rescore":
            p.add_argument("folders", nargs="*", type=Path, help="evaluation folders (default: every one under runs/eval)")
        if name == "resume":
            p.add_argument("extra", nargs=argparse.REMAINDER, help="e.g. -- hydra/launcher=submitit_slurm")
    p = sub.add_parser("video", help="an MP4 per episode of an evaluation folder, re-rendered from its records")
    p.add_argument("run", type=Path, help="an evaluation folder (runs/eval/...)")
    p.add_argument("episodes", nargs="*", help="episode ids (default: --videos)")
    p.add_argument("--videos", default="failures", help="without episode ids: N (the first N), failures or all")
    p.add_argument("--out", type=Path, help="the MP4's path (one episode only; default: RUN/videos/EPISODE.mp4)")
    p = sub.add_parser("onpolicy", help="a corpus of CORPUS plus the poses of a train-split evaluation, labelled by "
                                        "the oracle (DAgger; g2p/data/onpolicy.py)")
    p.add_argument("run", type=Path, help="an evaluation folder of split=train (e.g. of policy=dagger)")
    p.add_argument("--base", type=Path, required=True, help="the corpus to aggregate onto (runs/data/.../corpus/train)")
    p.add_argument("--out", type=Path, required=True, help="the new corpus's directory (train.corpus=... reads it)")
    p.add_argument("--tag", default="onpolicy", help="its episodes are {id}~TAG: one tag per DAgger round")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--per-call", type=int, default=1, help="a pose's row once per call made there (a learner asking "
                                                          "the same view at a wall), at most N times; 1: once per pose")
    args = ap.parse_args(argv)
    if args.command == "onpolicy":
        from g2p.data.corpus import format_stats
        from g2p.data.onpolicy import build_onpolicy_corpus

        try:
            summary = build_onpolicy_corpus(args.run, args.base, args.out, workers=args.workers, tag=args.tag,
                                            per_call=args.per_call)
        except (ValueError, FileNotFoundError) as e:  # a bad folder, corpus or tag: say which, no traceback
            print(f"python -m g2p onpolicy: {e}", file=sys.stderr)
            return 2
        print(f"corpus {summary.root}: {summary.built_now} on-policy episodes built now "
              f"({summary.samples_per_s:.0f} samples/s)\n" + format_stats(summary.stats)
              + "\non-policy rows: " + format_stats(summary.stats["onpolicy"]).replace("\n", "; "))
        return 0
    if args.command == "video":
        from g2p.video import episode_videos, evaluation_videos

        if args.out and len(args.episodes) != 1:
            ap.error("--out names one video: give exactly one episode id")
        made = episode_videos(args.run, args.episodes, args.out) if args.episodes \
            else evaluation_videos(args.run, args.videos)
        for path in made:
            print(path)
        if not made:
            print(f"no episode of {args.run} matches --videos {args.videos}")
        return 0
    if args.command == "status":
        from g2p.status import status

        states = status(args.runs)
        if not states:
            print(f"no experiments under {args.runs}/experiments: run python -m experiments")
            return 0
        for (exp, scale), n in Counter((s.experiment, s.scale) for s in states).items():
            counts = Counter(s.state for s in states if (s.experiment, s.scale) == (exp, scale))
            print(f"{exp} ({scale}): {n} stages: " + ", ".join(f"{counts[k]} {k}" for k in sorted(counts)))
        for s in states:
            if s.state != "complete":
                print(f"  {s.state:10s} {s.label}" + (f": {s.detail}" if s.detail else ""))
        return 0
    if args.command == "resume":
        from g2p.status import to_resume

        extra = [a for a in args.extra if a != "--"]
        runs = to_resume(args.runs)
        if not runs:
            print("nothing to resume: every stage is complete")
        rc = 0
        for argl in runs:
            print("python -m experiments " + " ".join(argl + extra), flush=True)
            rc = max(rc, subprocess.run([sys.executable, "-m", "experiments", *argl, *extra]).returncode)
        return rc
    from g2p.rescore import rescore

    folders = args.folders or sorted(p.parent for p in args.runs.glob("eval/*/*/records.parquet"))
    for folder in folders:
        r = rescore(folder)
        moved = {k: v for k, v in r["changed"].items() if v}
        print(f"rescored {folder}: {r['episodes']} episodes, " + (f"changed {moved}" if moved else "no value changed"))
    if folders:
        print("tables: make report (python -m analysis)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
