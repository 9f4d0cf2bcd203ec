"""The served model on loopback (``python -m g2p.serve``'s app under uvicorn in a process of
its own, as deployed, on 127.0.0.1; the real ``openai`` client here), the tiny model at random
weights; every request carries a new current frame and the same three history frames, as an
evaluation's do (frames rendered along a walk through one scene, so they compress as real ones):

  serve_overhead_ms       per decision, a request through the server over the same sample
                          decided in-process, the two back to back (median of 48 pairs; goal <= 5 ms),
                          in alternating order: the second of a pair runs 1-3 ms slower on
                          caches the first one's process left (both orders' medians printed)
  serve_batched_speedup   decisions/s with 8 concurrent clients over 1 (dynamic batching;
                          goal >= 3x on the tiny model)
  serve_http_floor_ms     the same request (messages built, sent, answer parsed) to an endpoint
                          that answers a constant: what the HTTP stack and the openai client
                          cost before the server does any work, a floor under serve_overhead_ms
"""
from __future__ import annotations

import importlib.util
import itertools
import socket
import time
from concurrent.futures import ThreadPoolExecutor
from multiprocessing import get_context

import numpy as np

N = 24  # decisions per measurement


def _frames(n: int) -> list[np.ndarray]:
    """``n`` different frames rendered along a walk through one scene (forward moves and turns
    at random): what an evaluation's requests carry, compressible as rendered frames are."""
    import tempfile
    from pathlib import Path

    from g2p.data.episodes import load_split, split_path
    from g2p.data.generate import DatasetSpec, build_dataset, scenes_dir
    from g2p.labels import Action
    from g2p.sim import make_simulator

    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        root = build_dataset(DatasetSpec(train_scenes=1, episodes_per_scene=1, val_seen_episodes=1, unseen_scenes=1,
                                         unseen_episodes_per_scene=1), Path(tmp), progress=False)
        e = load_split(split_path(root, "train")).episodes[0]
        sim = make_simulator("embedded", e.scene_id, scenes_dir(root))
        out = [sim.reset(e.start_position, e.start_heading).rgb]
        seen = {out[0].tobytes()}
        for _ in range(50 * n):
            if len(out) == n:
                break
            rgb = sim.step(Action(int(rng.choice([1, 1, 2, 3])))).rgb
            if rgb.tobytes() not in seen:
                seen.add(rgb.tobytes())
                out.append(rgb)
    if len(out) < n:
        raise RuntimeError(f"the walk saw {len(out)} different frames, not {n}")
    return out


def _policy():
    from g2p.history import build_history
    from g2p.model.tokenizer import load_tokenizer
    from g2p.model.vlm import ModelConfig, load_model
    from g2p.policies import VLMPolicy

    mc = ModelConfig()
    return VLMPolicy(load_model(mc).eval(), load_tokenizer(), mc.input_config(), build_history("vikeymem"))


def _serve(port: int, constant: bool) -> None:
    """The server in its own process, as deployed: ``g2p.serve``'s app around the tiny model
    (the same seed as the in-process one), or an endpoint that parses the body and answers a
    constant (the HTTP stack's floor)."""
    import torch
    import uvicorn
    from fastapi import FastAPI

    from g2p.config import ServeConfig
    from g2p.serve import make_app

    torch.set_num_threads(1)
    if constant:
        app = FastAPI()

        @app.post("/v1/chat/completions")
        async def completions(body: dict) -> dict:  # the JSON body parsed, as g2p.serve parses it
            return {"id": "c", "object": "chat.completion", "created": 0, "model": "g2p",
                    "choices": [{"index": 0, "message": {"role": "assistant", "content": "500, 500"},
                                 "finish_reason": "stop"}],
                    "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2}}
    else:
        app = make_app(_policy(), ServeConfig(port=port, max_batch=8, batch_wait_ms=5.0))
    uvicorn.run(app, host="127.0.0.1", port=port, log_level="error")


def _start(constant: bool):
    import httpx

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = get_context("spawn").Process(target=_serve, args=(port, constant), daemon=True)
    proc.start()
    deadline = time.time() + 300
    while time.time() < deadline and proc.is_alive():
        try:
            httpx.post(f"http://127.0.0.1:{port}/v1/chat/completions", json={"model": "g2p", "messages": []}, timeout=1)
            return proc, port
        except httpx.HTTPError:
            time.sleep(0.1)
    proc.kill()
    raise RuntimeError(f"the benchmark's server on port {port} did not start")


def run() -> dict[str, tuple[float, str]]:
    import httpx
    import torch
    from openai import OpenAI

    from g2p.memo import array_key
    from g2p.model.inputs import chat, encode_chat
    from g2p.remote import messages, post_completion

    torch.set_num_threads(1)
    policy = _policy()
    icfg = policy.input_cfg
    frames = _frames(4 + 12 * N + 8)  # rendered by the embedded simulator: what an evaluation sends
    frames, currents = frames[:4], frames[4:]  # every request a new current frame; the history frames repeat
    taken = itertools.count()  # atomic under the GIL: the concurrent clients take frames from it too

    keys = [array_key(f) for f in frames[1:]]  # as an agent's trajectory keys its frames

    def fresh():
        return chat(icfg, "walk to the kitchen and stop by the table", currents[next(taken)], frames[1:],
                    [np.zeros((0, 2))] * 3, generate=True, frame_keys=keys)
    c = fresh()
    server, port = _start(constant=False)
    floor_server, floor_port = _start(constant=True)
    client = OpenAI(base_url=f"http://127.0.0.1:{port}/v1", api_key="EMPTY", max_retries=0)

    def ask(c=None, client=client) -> str:  # what policy=openai does per call: the request built from the chat, then sent
        c = c or fresh()
        body = {"model": "g2p", "messages": messages(c.users, c.answers, c.images, c.keys), "temperature": 0.0,
                "max_tokens": 10}
        return post_completion(client, body).choices[0].message.content

    def in_process(c=None) -> str:  # what policy=vlm does per call: the chat encoded, then decided
        return policy.decide([encode_chat(policy.tok, icfg, c or fresh(), generate=True)], 1)[0]

    floor_client = OpenAI(base_url=f"http://127.0.0.1:{floor_port}/v1", api_key="EMPTY", max_retries=0)

    def ask_floor() -> str:
        return ask(client=floor_client)

    try:
        ask_floor()
        t0 = time.perf_counter()
        for _ in range(N):
            ask_floor()
        floor = (time.perf_counter() - t0) / N
        assert ask(c) == in_process(c)  # warm both paths; the same answer
        pairs = []  # the same new sample decided in-process and served, back to back: the machine's drift hits both
        for i in range(2 * N):  # the order alternates: whichever runs second finds the caches the first one left
            c = fresh()
            first, second = (in_process, ask) if i % 2 == 0 else (ask, in_process)
            t0 = time.perf_counter()
            first(c)
            t1 = time.perf_counter()
            second(c)
            t2 = time.perf_counter()
            pairs.append((t1 - t0, t2 - t1) if i % 2 == 0 else (t2 - t1, t1 - t0))
        for k, name in ((0, "in-process first"), (1, "served first")):
            print(f"# overhead {name}: {1000 * np.median([b - a for a, b in pairs[k::2]]):.2f} ms")
        local, served = (float(np.median([p[k] for p in pairs])) for k in (0, 1))
        overhead = float(np.median([b - a for a, b in pairs]))
        phases = httpx.get(f"http://127.0.0.1:{port}/metrics", timeout=10).json()["mean_ms"]
        with ThreadPoolExecutor(8) as pool:
            t0 = time.perf_counter()
            list(pool.map(lambda _: ask(), range(8 * N)))
            concurrent = 8 * N / (time.perf_counter() - t0)
    finally:
        for proc in (server, floor_server):
            proc.kill()
            proc.join(10)
    stack = [m if importlib.util.find_spec(m) else f"no {m}" for m in ("uvloop", "httptools")]
    print(f"# uvicorn (loop and http 'auto'): {', '.join(stack)}")  # without them: asyncio and h11, ~1 ms slower
    print("# server-side mean ms per request: " + ", ".join(f"{k} {v:.1f}" for k, v in phases.items()) +
          f"; in-process decision {1000 * local:.1f}, served {1000 * served:.1f}")
    return {"serve_overhead_ms": (1000 * overhead, "ms/decision"), "serve_http_floor_ms": (1000 * floor, "ms"),
            "serve_batched_speedup": (concurrent * served, "x")}
