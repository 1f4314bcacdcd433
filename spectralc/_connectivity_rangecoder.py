"""Adaptive binary range coder (LZMA style) for the connectivity symbols.

Numba kernels only. The coder state lives in small int64 arrays so that one
compiled traversal can drive either the encoder or the decoder:

* encoder state ``enc = [low, range, cache, cache_size, out_pos]`` writing
  into a preallocated ``uint8`` buffer;
* decoder state ``dec = [code, range, in_pos, overrun]`` reading from a
  ``uint8`` buffer; reading past the end yields zero bytes and counts the
  overrun, so a truncated stream can never read out of bounds.

Each model packs a 16-bit estimate of "bit is 0" (low 16 bits) and how
many bits it has seen (capped). It is the running frequency of zeros over
its first ``ADAPT_LIMIT`` bits (rate 1/(n + 2)), so rare contexts learn
fast and busy ones settle to precise estimates, then it tracks drift with
rate 1/ADAPT_LIMIT. (Measured on the bunny, horse and three small meshes:
2-4 % fewer bytes than LZMA's fixed shift-5 update.)

Note: numba's on-disk cache keys a compiled function on its own source
file only, and the kernels of :mod:`._connectivity_symbols` inline
these ones: after editing this file, delete the ``_connectivity_*`` cache
files in ``__pycache__`` (or touch the symbol coder module).
"""

from __future__ import annotations

from ._kernels import kernel
import numpy as np

PROB_BITS = 16
PROB_ONE = 1 << PROB_BITS
PROB_INIT = PROB_ONE // 2
# Probabilities stay this far from 0 and 1 so a surprise costs at most ~11 bits.
PROB_MIN = 1 << 5
# A model averages its first ADAPT_LIMIT bits (rate 1/(n + 2)), then keeps
# adapting with rate 1/ADAPT_LIMIT.
ADAPT_LIMIT = 128
_P_MASK = 0xFFFF
_TOP = 1 << 24
_MASK32 = 0xFFFFFFFF


def new_probs(n):
    """Return ``n`` fresh bit models (all at probability 1/2).

    Parameters
    ----------
    n : int
        Number of binary contexts.

    Returns
    -------
    (n,) int64 array

    Example
    -------
    >>> new_probs(3).tolist()
    [32768, 32768, 32768]
    """
    return np.full(n, PROB_INIT, dtype=np.int64)


@kernel(cache=True, inline="always")
def _adapt(model, bit):
    """Move a model towards ``bit`` with rate 1/(bits seen + 2), at least 1/ADAPT_LIMIT."""
    p = model & _P_MASK
    seen = model >> 16
    rate = min(seen + 2, ADAPT_LIMIT)
    if bit == 0:
        p += (PROB_ONE - p) // rate
    else:
        p -= p // rate
    p = min(max(p, PROB_MIN), PROB_ONE - PROB_MIN)
    return p | (min(seen + 1, ADAPT_LIMIT) << 16)


@kernel(cache=True)
def encoder_state():
    """Fresh encoder state ``[low, range, cache, cache_size, out_pos]``."""
    s = np.zeros(5, dtype=np.int64)
    s[1] = _MASK32
    s[3] = 1
    return s


@kernel(cache=True)
def _shift_low(s, out):
    low = s[0]
    if low < 0xFF000000 or low > _MASK32:
        carry = low >> 32
        temp = s[2]
        while True:
            out[s[4]] = (temp + carry) & 0xFF
            s[4] += 1
            temp = 0xFF
            s[3] -= 1
            if s[3] == 0:
                break
        s[2] = (low >> 24) & 0xFF
    s[3] += 1
    s[0] = (low & 0x00FFFFFF) << 8


@kernel(cache=True)
def encode_bit(s, out, probs, ctx, bit):
    """Code one ``bit`` with the adaptive model ``probs[ctx]``."""
    p = probs[ctx] & _P_MASK
    bound = (s[1] >> PROB_BITS) * p
    if bit == 0:
        s[1] = bound
    else:
        s[0] += bound
        s[1] -= bound
    probs[ctx] = _adapt(probs[ctx], bit)
    while s[1] < _TOP:
        s[1] = (s[1] << 8) & _MASK32
        _shift_low(s, out)


@kernel(cache=True)
def encoder_finish(s, out):
    """Flush the encoder; return the number of bytes written."""
    for _ in range(5):
        _shift_low(s, out)
    return s[4]


@kernel(cache=True)
def _next_byte(s, data):
    if s[2] < data.shape[0]:
        b = np.int64(data[s[2]])
    else:
        b = np.int64(0)
        s[3] += 1
    s[2] += 1
    return b


@kernel(cache=True)
def decoder_state(data):
    """Decoder state ``[code, range, in_pos, overrun]`` primed from ``data``."""
    s = np.zeros(4, dtype=np.int64)
    s[1] = _MASK32
    for _ in range(5):
        s[0] = ((s[0] << 8) | _next_byte(s, data)) & _MASK32
    return s


@kernel(cache=True)
def decode_bit(s, data, probs, ctx):
    """Decode one bit with the adaptive model ``probs[ctx]``."""
    p = probs[ctx] & _P_MASK
    bound = (s[1] >> PROB_BITS) * p
    if s[0] < bound:
        s[1] = bound
        bit = 0
    else:
        s[0] -= bound
        s[1] -= bound
        bit = 1
    probs[ctx] = _adapt(probs[ctx], bit)
    while s[1] < _TOP:
        s[1] = (s[1] << 8) & _MASK32
        s[0] = ((s[0] << 8) | _next_byte(s, data)) & _MASK32
    return bit
