"""Greedy decoding of an answer, constrained to the paradigm's output language (Sec. 3.3).

:class:`OutputGrammar` is a token trie over :func:`g2p.paradigms.output_forms` (each digit a
wildcard over the ten digit tokens) ending in ``<|im_end|>``. With ``constrained=True`` every
step takes the best-scoring token the trie allows, so the text always parses; with
``constrained=False`` decoding is free greedy up to ``max_new_tokens`` and the caller's parser
validates (and counts) what came out. The semantic embeddings act here exactly as in
training, because the prompt is embedded by :meth:`Goal2PixelVLM.embed` before prefill.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from g2p.model.tokenizer import IM_END, digit_token_ids
from g2p.paradigms import output_forms

WILDCARD = -1


class OutputGrammar:
    """Token trie of one paradigm round's answers: ``allowed(node)`` and ``advance(node, id)``."""

    def __init__(self, tok, paradigm: str, round: int = 1) -> None:
        self.digits = digit_token_ids(tok)
        self.eos = tok.convert_tokens_to_ids(IM_END)
        self.nodes: list[dict[int, int]] = [{}]
        for form in output_forms(paradigm, round):
            node = 0
            for t in tok(form, add_special_tokens=False)["input_ids"] + [self.eos]:
                key = WILDCARD if t in self.digits else t
                node = self.nodes[node].setdefault(key, len(self.nodes))
                if node == len(self.nodes):
                    self.nodes.append({})
        self.depth = max(len(tok(f, add_special_tokens=False)["input_ids"]) for f in output_forms(paradigm, round)) + 1

    def allowed(self, node: int) -> list[int]:
        keys = self.nodes[node]
        return [k for k in keys if k != WILDCARD] + (self.digits if WILDCARD in keys else [])

    def advance(self, node: int, token: int) -> int:
        keys = self.nodes[node]
        return keys[token] if token in keys else keys[WILDCARD]


@dataclass(frozen=True)
class Generation:
    """Per sample: the answer text, its tokens, and each token's log-probability under the
    model's unconstrained distribution (low values flag answers the grammar forced)."""

    texts: list[str]
    tokens: list[list[int]]
    logprobs: list[list[float]]


@torch.no_grad()
def greedy(model, batch: dict[str, torch.Tensor], tok, grammar: OutputGrammar | None,
           max_new_tokens: int = 32, scores: bool = True) -> Generation:
    """Greedy answers for a left-padded batch (:func:`g2p.model.inputs.collate` with
    ``left_pad=True``); ``grammar=None`` decodes freely.

    ``scores=False`` with a grammar skips the log-probabilities (``logprobs`` stay empty):
    each step then scores only the tokens the grammar allows (a few of 151k), the same
    choice at a fraction of the cost of the full vocabulary head."""
    batch = {k: v.to(model.device) for k, v in batch.items()}
    mask = batch["attention_mask"]
    embeds = model.embed(batch["input_ids"], batch["pixel_values"], batch["image_flags"])
    pos = (mask.cumsum(-1) - 1).clamp(min=0)
    out = model.model.language_model(inputs_embeds=embeds, attention_mask=mask, position_ids=pos, use_cache=True)
    cache, hidden = out.cache, out.last_hidden_state[:, -1]
    n = len(mask)
    nodes, done = [0] * n, [False] * n
    tokens: list[list[int]] = [[] for _ in range(n)]
    logprobs: list[list[float]] = [[] for _ in range(n)]
    eos = tok.convert_tokens_to_ids(IM_END)
    steps = grammar.depth if grammar is not None else max_new_tokens
    head = model.lm_head.weight
    for _ in range(steps):
        allowed = [grammar.allowed(nodes[i]) if not done[i] else [eos] for i in range(n)] if grammar is not None else None
        if allowed is not None and not scores:
            nxt = torch.tensor([a[int((head[a] @ hidden[i]).argmax())] for i, a in enumerate(allowed)], device=hidden.device)
        else:
            logits = model.lm_head(hidden).float()
            logp = logits.log_softmax(-1)
            if allowed is not None:
                allow = torch.full_like(logits, float("-inf"))
                for i, a in enumerate(allowed):
                    allow[i, a] = 0.0
                logits = logits + allow
            nxt = logits.argmax(-1)
        for i in range(n):
            if done[i]:
                continue
            t = int(nxt[i])
            if t == eos:
                done[i] = True
                continue
            tokens[i].append(t)
            if scores or grammar is None:
                logprobs[i].append(float(logp[i, t]))
            if grammar is not None:
                nodes[i] = grammar.advance(nodes[i], t)
        if all(done):
            break
        mask = torch.cat([mask, mask.new_ones((n, 1))], dim=1)
        pos = pos[:, -1:] + 1
        out = model.model.language_model(input_ids=nxt[:, None], attention_mask=mask, position_ids=pos, cache=cache,
                                         use_cache=True)
        cache, hidden = out.cache, out.last_hidden_state[:, -1]
    return Generation([tok.decode(t) for t in tokens], tokens, logprobs)
