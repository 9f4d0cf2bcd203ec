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
from transformers import DynamicCache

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


class PromptPrefix:
    """Prefix caching (vLLM's): the key/value states of the tokens every prompt starts with
    (:func:`g2p.model.inputs.prompt_prefix`: the chat header and App. A's text up to the
    instruction, about half of a tiny-model prompt) computed once, so a prefill runs only
    what follows. Causal attention makes them the states the full prefill computes."""

    def __init__(self, model, ids: list[int]) -> None:
        self.ids = torch.tensor(ids, dtype=torch.long, device=model.device)
        with torch.no_grad():
            out = model.model.language_model(inputs_embeds=model.get_input_embeddings()(self.ids[None]), use_cache=True)
        self.states = [(k, v) for k, v, *_ in out.cache]

    def __len__(self) -> int:
        return len(self.ids)

    def starts(self, ids: torch.Tensor, mask: torch.Tensor) -> torch.Tensor | None:
        """Where each left-padded row's tokens begin, if every row starts with the prefix and
        has a token after it (else ``None``: the full prefill)."""
        begin, p = mask.argmax(-1), len(self.ids)
        if p == 0 or int(begin.max()) + p >= ids.shape[1]:
            return None
        rows = ids[torch.arange(len(ids), device=ids.device)[:, None], begin[:, None] + torch.arange(p, device=ids.device)]
        return begin if bool((rows == self.ids).all()) else None

    def cache(self, n: int) -> DynamicCache:
        return DynamicCache(ddp_cache_data=[(k.expand(n, -1, -1, -1), v.expand(n, -1, -1, -1)) for k, v in self.states])


@dataclass(frozen=True)
class Generation:
    """Per sample: the answer text, its tokens, and each token's log-probability under the
    model's unconstrained distribution (low values flag answers the grammar forced)."""

    texts: list[str]
    tokens: list[list[int]]
    logprobs: list[list[float]]


@torch.no_grad()
def prefill(model, batch: dict[str, torch.Tensor], prefix: PromptPrefix | None = None):
    """The prompt through the model: ``(attention mask, position ids, cache, last hidden state
    per row)``, from ``prefix``'s cached states when every row begins with it; the images'
    visual features from ``batch["image_features"]`` where the caller has them."""
    mask = batch["attention_mask"]
    embeds = model.embed(batch["input_ids"], batch["pixel_values"], batch["image_flags"], batch.get("image_features"))
    begin = prefix.starts(batch["input_ids"], mask) if prefix is not None else None
    if begin is None:
        pos = (mask.cumsum(-1) - 1).clamp(min=0)
        out = model.model.language_model(inputs_embeds=embeds, attention_mask=mask, position_ids=pos, use_cache=True)
    else:  # the rows after the prefix, left-padded among themselves, attend to its cached states
        p, width = len(prefix), mask.shape[1]
        keep = width - int(begin.min()) - p
        cols = torch.arange(width - keep, width, device=mask.device)
        mask = torch.cat([mask.new_ones((len(mask), p)), (cols[None] >= (begin[:, None] + p)).to(mask.dtype)], dim=1)
        pos = (mask.cumsum(-1) - 1).clamp(min=0)[:, p:]
        out = model.model.language_model(inputs_embeds=embeds[:, width - keep:], attention_mask=mask, position_ids=pos,
                                         cache=prefix.cache(len(mask)), use_cache=True)
    return mask, pos, out.cache, out.last_hidden_state[:, -1]


@torch.no_grad()
def greedy(model, batch: dict[str, torch.Tensor], tok, grammar: OutputGrammar | None,
           max_new_tokens: int = 32, scores: bool = True, prefix: PromptPrefix | None = None) -> Generation:
    """Greedy answers for a left-padded batch (:func:`g2p.model.inputs.collate` with
    ``left_pad=True``); ``grammar=None`` decodes freely.

    ``scores=False`` with a grammar skips the log-probabilities (``logprobs`` stay empty):
    each step then scores only the tokens the grammar allows (a few of 151k), the same
    choice at a fraction of the cost of the full vocabulary head, and the tokens the grammar
    then forces on every row (the ``, `` of a pixel answer) go into the next forward pass with
    the chosen one, so "XXX, YYY" takes five forward passes after the prefill instead of eight,
    and the forced ``<|im_end|>`` none. With ``prefix`` the prefill starts from its cached
    states when every row begins with it."""
    mask, pos, cache, hidden = prefill(model, {k: v.to(model.device) for k, v in batch.items()}, prefix)
    n = len(mask)
    nodes, done = [0] * n, [False] * n
    tokens: list[list[int]] = [[] for _ in range(n)]
    logprobs: list[list[float]] = [[] for _ in range(n)]
    eos = tok.convert_tokens_to_ids(IM_END)
    steps = grammar.depth if grammar is not None else max_new_tokens
    head = model.lm_head.weight
    jump = grammar is not None and not scores  # forced tokens go in without being scored
    for _ in range(steps):
        if jump:
            nxt = torch.empty(n, dtype=torch.long, device=hidden.device)
            groups: dict[tuple[int, ...], list[int]] = {}
            for i in range(n):
                groups.setdefault(tuple(grammar.allowed(nodes[i])) if not done[i] else (eos,), []).append(i)
            for allowed, rows in groups.items():  # the rows at one grammar node: one small matmul
                a = torch.tensor(allowed, device=hidden.device)
                nxt[rows] = a[(hidden[rows] @ head[a].T).argmax(-1)]
        else:
            logits = model.lm_head(hidden).float()
            logp = logits.log_softmax(-1)
            if grammar is not None:
                allow = torch.full_like(logits, float("-inf"))
                for i in range(n):
                    allow[i, grammar.allowed(nodes[i]) if not done[i] else [eos]] = 0.0
                logits = logits + allow
            nxt = logits.argmax(-1)
        feed = [nxt.tolist()]
        while True:  # with jump, the tokens the grammar then forces on every row join the same forward pass
            for i, t in enumerate(feed[-1]):
                if done[i]:
                    continue
                if t == eos:
                    done[i] = True
                    continue
                tokens[i].append(t)
                if scores or grammar is None:
                    logprobs[i].append(float(logp[i, t]))
                if grammar is not None:
                    nodes[i] = grammar.advance(nodes[i], t)
            if all(done) or not jump:
                break
            forced = [grammar.allowed(nodes[i]) if not done[i] else [eos] for i in range(n)]
            if any(len(a) != 1 for a in forced):
                break
            feed.append([a[0] for a in forced])
        if all(done):
            break
        ids = torch.tensor(feed, device=hidden.device).T  # (n, tokens fed)
        mask = torch.cat([mask, mask.new_ones((n, ids.shape[1]))], dim=1)
        pos = pos[:, -1:] + torch.arange(1, ids.shape[1] + 1, device=pos.device)
        out = model.model.language_model(input_ids=ids, attention_mask=mask, position_ids=pos, cache=cache,
                                         use_cache=True)
        cache, hidden = out.cache, out.last_hidden_state[:, -1]
    return Generation([tok.decode(t) for t in tokens], tokens, logprobs)
