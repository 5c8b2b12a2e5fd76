"""Sampling of the in-process llama.cpp backend: a sampler chain, a lazily applied grammar
and jump-forward over text the grammar forces.

A token is sampled without the grammar first and kept if the grammar accepts it; only a
rejected token triggers the full masked resample (what llama.cpp's own ``common_sampler``
does). :meth:`Sampler.forced_bytes` finds the bytes a grammar admits as the only continuation,
with :class:`JumpTables` (per-token first bytes and single-byte tokens) built once per model;
the caller takes what it appends with :meth:`Sampler.accept_bytes`.
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from llm_assist.llm.errors import LLMConfigError, LLMServerError
from llm_assist.llm.types import SamplingParams

__all__ = ["JumpTables", "Sampler", "build_jump_tables"]

# llama-cpp-python's sampling defaults, kept so in-process and llama_cpp.server replies match.
_TOP_K = 40
_MIN_P = 0.05


@dataclass(frozen=True, slots=True)
class JumpTables:
    """Vocabulary facts for jump-forward decoding.

    Attributes:
        first_byte: ``(n_vocab,)`` int16, first byte of each token's text, -1 if it has none.
        byte_token: Token whose text is exactly that one byte, per byte value (-1 if none).
        probe_ids: Single-byte tokens of printable ASCII, tab and newline, then the EOG token:
            a cheap first test of whether the next byte is forced.
    """

    first_byte: np.ndarray
    byte_token: np.ndarray
    probe_ids: np.ndarray


def build_jump_tables(llm: Any, eog: int) -> JumpTables:
    n_vocab = int(llm.n_vocab())
    first = np.full(n_vocab, -1, dtype=np.int16)
    byte_token = np.full(256, -1, dtype=np.int64)
    for tok in range(n_vocab):
        piece = bytes(llm.detokenize([tok]))
        if piece:
            first[tok] = piece[0]
            if len(piece) == 1 and byte_token[piece[0]] < 0:
                byte_token[piece[0]] = tok
    probe = [int(byte_token[b]) for b in (9, 10, *range(32, 127)) if byte_token[b] >= 0]
    return JumpTables(first, byte_token, np.array([*probe, eog], dtype=np.int32))


class Sampler:
    """One completion's samplers: a plain chain plus an optional grammar, freed by :meth:`close`.

    Sampling draws from the chain alone and keeps the token when the grammar accepts it;
    otherwise the grammar masks the full candidate set and the chain resamples from what is left.
    """

    def __init__(self, lc: Any, llm: Any, params: SamplingParams, seed: int, gbnf: str | None,
                 candidates: Any, jump: JumpTables | None = None) -> None:
        self._lc = lc
        self._ctx = llm.ctx
        self._candidates = candidates
        self._view = np.ctypeslib.as_array(candidates)
        self._jump = jump
        self._chain = lc.llama_sampler_chain_init(lc.llama_sampler_chain_default_params())
        if params.temperature <= 0.0:
            lc.llama_sampler_chain_add(self._chain, lc.llama_sampler_init_greedy())
        else:
            for smpl in (lc.llama_sampler_init_top_k(_TOP_K),
                         lc.llama_sampler_init_top_p(params.top_p, 1),
                         lc.llama_sampler_init_min_p(_MIN_P, 1),
                         lc.llama_sampler_init_temp(params.temperature),
                         lc.llama_sampler_init_dist(seed & 0xFFFFFFFF)):
                lc.llama_sampler_chain_add(self._chain, smpl)
        self._grammar = None
        if gbnf is not None:
            vocab = lc.llama_model_get_vocab(llm.model)
            self._grammar = lc.llama_sampler_init_grammar(vocab, gbnf.encode("utf-8"), b"root")
            if not self._grammar:
                self.close()
                raise LLMConfigError("llama.cpp rejected the grammar")
        self._one = (lc.llama_token_data * 1)()
        n_probe = 0 if jump is None else len(jump.probe_ids)
        self._probe = (lc.llama_token_data * max(1, n_probe))()
        self._probe_view = np.ctypeslib.as_array(self._probe)
        self.full_resamples = 0

    def _grammar_accepts(self, token: int) -> bool:
        one = self._one
        one[0].id, one[0].logit, one[0].p = token, 1.0, 0.0
        arr = self._lc.llama_token_data_array(data=one, size=1, selected=-1, sorted=False)
        self._lc.llama_sampler_apply(self._grammar, ctypes.byref(arr))
        return math.isfinite(one[0].logit)

    def sample(self) -> int:
        """Sample the next token from the context's last logits and advance the grammar."""
        lc = self._lc
        token = int(lc.llama_sampler_sample(self._chain, self._ctx, -1))
        if self._grammar is None:
            return token
        if not self._grammar_accepts(token):
            self.full_resamples += 1
            n_vocab = self._view.shape[0]
            logits = np.ctypeslib.as_array(lc.llama_get_logits_ith(self._ctx, -1), shape=(n_vocab,))
            self._view["id"] = np.arange(n_vocab, dtype=np.int32)
            self._view["logit"] = logits
            self._view["p"] = 0.0
            arr = lc.llama_token_data_array(data=self._candidates, size=n_vocab, selected=-1,
                                            sorted=False)
            lc.llama_sampler_apply(self._grammar, ctypes.byref(arr))
            lc.llama_sampler_apply(self._chain, ctypes.byref(arr))
            if arr.selected < 0 or not math.isfinite(arr.data[arr.selected].logit):
                raise LLMServerError("the grammar admits no continuation")
            token = int(arr.data[arr.selected].id)
        lc.llama_sampler_accept(self._grammar, token)
        return token

    def _valid_mask(self, grammar: Any, data: Any, view: np.ndarray, ids: np.ndarray
                    ) -> np.ndarray:
        """Which of ``ids`` ``grammar`` accepts next (leaves its state unchanged)."""
        view["id"] = ids
        view["logit"] = 0.0
        view["p"] = 0.0
        arr = self._lc.llama_token_data_array(data=data, size=len(ids), selected=-1,
                                              sorted=False)
        self._lc.llama_sampler_apply(grammar, ctypes.byref(arr))
        mask: np.ndarray = np.isfinite(view["logit"][: len(ids)])
        return mask

    def forced_bytes(self, limit: int) -> bytes:
        """The bytes the grammar allows as the only continuation (the grammar stays where it
        is: :meth:`accept_bytes` advances it over what the caller takes).

        A byte is forced when every token the grammar accepts starts with it and the sequence
        may not end here. A cheap probe over single-byte tokens rules most positions out before
        the exact check over the whole vocabulary.
        """
        jump = self._jump
        if self._grammar is None or jump is None:
            return b""
        lc = self._lc
        grammar = lc.llama_sampler_clone(self._grammar)
        out = bytearray()
        try:
            n_vocab = self._view.shape[0]
            all_ids = np.arange(n_vocab, dtype=np.int32)
            while len(out) < limit:
                probe_ok = self._valid_mask(grammar, self._probe, self._probe_view,
                                            jump.probe_ids)
                if probe_ok[-1] or probe_ok[:-1].sum() > 1:
                    break  # the reply may end here, or two different bytes may follow
                valid = self._valid_mask(grammar, self._candidates, self._view, all_ids)
                firsts = np.unique(jump.first_byte[valid])
                if len(firsts) != 1 or firsts[0] < 0 or jump.byte_token[firsts[0]] < 0:
                    break
                byte = int(firsts[0])
                lc.llama_sampler_accept(grammar, int(jump.byte_token[byte]))
                out.append(byte)
        finally:
            lc.llama_sampler_free(grammar)
        return bytes(out)

    def accept_bytes(self, data: bytes) -> None:
        """Advance the grammar over ``data`` (a prefix of :meth:`forced_bytes`)."""
        if self._grammar is None or self._jump is None:
            return
        for byte in data:
            self._lc.llama_sampler_accept(self._grammar, int(self._jump.byte_token[byte]))

    def close(self) -> None:
        for name in ("_grammar", "_chain"):
            smpl = getattr(self, name, None)
            if smpl:
                self._lc.llama_sampler_free(smpl)
            setattr(self, name, None)
