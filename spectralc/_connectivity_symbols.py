"""Range coding of CLERS symbols with exact valence contexts (numba).

The symbols are coded last to first. Read backwards, a CLERS string can be
decoded without any look-ahead (Isenburg & Snoeyink's "Spirale Reversi"):
each symbol adds its triangle to a growing set of disks whose boundary
loops are known vertex by vertex. So before a symbol is coded, both sides
know how many of the *later* triangles touch each end of its successor's
gate -- for a C triangle the count at its tip is exactly the tip's valence
minus one, the quantity Draco's valence coder predicts from (other counts
can fall short at a vertex that still has slots on several loops). Those
two counts, capped, and the two symbols coded before form the context of
an adaptive binary model per decision (C?, R?, L?, E?).

Numba's cache keys these kernels on this file only: after changing the
symbol values in :mod:`._connectivity_edgebreaker` or the range coder,
delete the ``_connectivity_*`` cache files in ``__pycache__``.

The reverse pass is only a context model: the triangles themselves are
rebuilt afterwards by the forward zip decoder. Where the string is not a
plain genus-0 traversal (handles, several components, corrupted data) the
loops it tracks are merely wrong, never out of bounds, so both sides still
agree and only compression suffers.

Reverse steps, with the gate stored as the loop slot of its right end ``p``
(its left end is ``next_slot[p]``, the tip of a C, L or S)::

    C  the tip closes: unlink it             L  new slot between p and tip
    R  new slot x between p and tip, gate x  E  new 3-slot loop, push gate
    S  pop a gate and merge both loops at the tip
"""

from __future__ import annotations

from ._kernels import kernel
import numpy as np

from ._connectivity_edgebreaker import SYM_C, SYM_E, SYM_L, SYM_R, SYM_S
from ._connectivity_rangecoder import (
    decode_bit,
    decoder_state,
    encode_bit,
    encoder_finish,
    encoder_state,
)

_COUNT_CAP = 10
_N_NODES = 4  # binary decisions per CLERS symbol: C?, R?, L?, E?
N_CONTEXTS = 25 * _COUNT_CAP * _COUNT_CAP * _N_NODES


@kernel(cache=True, inline="always")
def _new_loop(next_slot, count, first):
    """Three fresh slots in a loop, each touched by one triangle; returns the first."""
    next_slot[first] = first + 1
    next_slot[first + 1] = first + 2
    next_slot[first + 2] = first
    count[first] = 1
    count[first + 1] = 1
    count[first + 2] = 1
    return first


@kernel(cache=True)
def _new_loops(n_symbols):
    """Empty reverse-decoding state for ``n_symbols`` symbols.

    ``next_slot``/``count`` hold the loops and the triangles seen at each
    slot, ``stack`` the gates of the loops set aside, ``state`` is
    ``[gate, n_slots, stack size]``. Before the last symbol (an E in a valid
    string) there is no loop yet; a dummy one keeps every step defined
    whatever the string.
    """
    next_slot = np.empty(3 * n_symbols + 3, dtype=np.int64)
    count = np.zeros(3 * n_symbols + 3, dtype=np.int64)
    stack = np.empty(n_symbols + 1, dtype=np.int64)
    state = np.array([_new_loop(next_slot, count, 0), 3, 0], dtype=np.int64)
    return next_slot, count, stack, state


@kernel(cache=True, inline="always")
def _add_triangle(sym, next_slot, count, stack, state):
    """Reverse step: add the triangle of ``sym`` at the current gate."""
    p = state[0]
    tip = next_slot[p]
    if sym == SYM_S and state[2] == 0:
        sym = SYM_L  # no loop to merge with (not a valid traversal)
    if sym == SYM_C:
        after = next_slot[tip]
        count[p] += 1
        count[after] += 1
        next_slot[p] = after
    elif sym == SYM_L or sym == SYM_R:
        x = state[1]
        state[1] += 1
        count[x] = 1
        count[p] += 1
        count[tip] += 1
        next_slot[p] = x
        next_slot[x] = tip
        if sym == SYM_R:
            state[0] = x
    elif sym == SYM_E:
        stack[state[2]] = p
        state[2] += 1
        state[0] = _new_loop(next_slot, count, state[1])
        state[1] += 3
    else:
        # The popped loop's gate starts at the same tip: one vertex.
        state[2] -= 1
        other = stack[state[2]]
        left = next_slot[other]
        count[other] += count[tip] + 1
        count[p] += 1
        count[left] += 1
        next_slot[other] = next_slot[tip]
        next_slot[p] = left


@kernel(cache=True)
def gate_counts(symbols):
    """Triangles after each symbol's triangle that touch the ends of the next gate.

    For a symbol other than E of a genus-0 traversal, the next triangle is
    attached to the gate of the symbol's triangle; the two counts are then
    exactly how many triangles from that next one on touch its gate's right
    and left end. These are the coding contexts of :func:`code_symbols`.

    Parameters
    ----------
    symbols : (s,) int8 array
        CLERS symbols in traversal order.

    Returns
    -------
    (s, 2) int64 array
        Counts at the right and the left end of the gate.

    Example
    -------
    >>> gate_counts(np.array([0, 2, 3], dtype=np.int8)).tolist()  # a tetrahedron
    [[1, 2], [1, 1], [1, 1]]
    """
    next_slot, count, stack, state = _new_loops(symbols.shape[0])
    out = np.empty((symbols.shape[0], 2), dtype=np.int64)
    for k in range(symbols.shape[0] - 1, -1, -1):
        out[k, 0] = count[state[0]]
        out[k, 1] = count[next_slot[state[0]]]
        _add_triangle(symbols[k], next_slot, count, stack, state)
    return out


@kernel(size=2, cache=True)
def code_symbols(decoding, symbols, n_symbols, data, probs):
    """Range-code (or decode) ``n_symbols`` CLERS symbols, last to first.

    Parameters
    ----------
    decoding : bool
        True: read the symbols from ``data``. False: code ``symbols`` into it.
    symbols : (n_symbols,) int8 array
        Symbols in traversal order (ignored when decoding).
    n_symbols : int
    data : uint8 array
        Range-coded input when decoding; output buffer when encoding (at
        least ``6 * n_symbols + 16`` bytes: a symbol takes at most four
        decisions of at most 11 bits each).
    probs : (N_CONTEXTS,) int64 array
        Fresh bit models (see :func:`.new_probs`).

    Returns
    -------
    symbols : (n_symbols,) int8 array
        The symbols in traversal order.
    n_bytes : int
        Bytes written (encoding) or consumed (decoding).
    ok : bool
        False if decoding ran past the end of ``data``.

    Example
    -------
    >>> from spectralc._connectivity_rangecoder import new_probs
    >>> s = np.array([0, 0, 2, 3], dtype=np.int8)
    >>> buf = np.zeros(64, dtype=np.uint8)
    >>> _, k, _ = code_symbols(False, s, 4, buf, new_probs(N_CONTEXTS))
    >>> code_symbols(True, s[:0], 4, buf[:k].copy(), new_probs(N_CONTEXTS))[0].tolist()
    [0, 0, 2, 3]
    """
    out = np.empty(n_symbols, dtype=np.int8)
    next_slot, count, stack, state = _new_loops(n_symbols)
    if decoding:
        dec = decoder_state(data)
        enc = np.zeros(5, dtype=np.int64)
    else:
        enc = encoder_state()
        dec = np.zeros(4, dtype=np.int64)
    history = SYM_E * 6
    for k in range(n_symbols - 1, -1, -1):
        right_count = min(count[state[0]], _COUNT_CAP - 1)
        left_count = min(count[next_slot[state[0]]], _COUNT_CAP - 1)
        ctx = ((history * _COUNT_CAP + right_count) * _COUNT_CAP + left_count) * _N_NODES
        if decoding:
            if decode_bit(dec, data, probs, ctx) == 0:
                sym = SYM_C
            elif decode_bit(dec, data, probs, ctx + 1) == 0:
                sym = SYM_R
            elif decode_bit(dec, data, probs, ctx + 2) == 0:
                sym = SYM_L
            elif decode_bit(dec, data, probs, ctx + 3) == 0:
                sym = SYM_E
            else:
                sym = SYM_S
            if dec[3] > 8:
                return out, min(dec[2], data.shape[0]), False
        else:
            sym = int(symbols[k])  # an int8 element: Python arithmetic would wrap it at 127, numba widens it
            encode_bit(enc, data, probs, ctx, 0 if sym == SYM_C else 1)
            if sym != SYM_C:
                encode_bit(enc, data, probs, ctx + 1, 0 if sym == SYM_R else 1)
                if sym != SYM_R:
                    encode_bit(enc, data, probs, ctx + 2, 0 if sym == SYM_L else 1)
                    if sym != SYM_L:
                        encode_bit(enc, data, probs, ctx + 3, 0 if sym == SYM_E else 1)
        out[k] = sym
        history = (history * 5 + sym) % 25
        _add_triangle(sym, next_slot, count, stack, state)
    if decoding:
        return out, min(dec[2], data.shape[0]), True
    return out, encoder_finish(enc, data), True


#: The binary decisions (node, bit) that code each symbol: C? then R? then L? then E? (S: none of them).
_DECISIONS = {SYM_C: ((0, 0),), SYM_R: ((0, 1), (1, 0)), SYM_L: ((0, 1), (1, 1), (2, 0)),
              SYM_E: ((0, 1), (1, 1), (2, 1), (3, 0)), SYM_S: ((0, 1), (1, 1), (2, 1), (3, 1))}
#: A decoded symbol by how many decisions said "no" first (the order of :data:`_DECISIONS`).
_BY_NOES = (SYM_C, SYM_R, SYM_L, SYM_E, SYM_S)


@code_symbols.vectorised
def _code_symbols_lists(decoding, symbols, n_symbols, data, probs):
    """:func:`code_symbols` on Python ints and lists, for Python runs (the loops on numpy scalars cost 0.01 s on 2,000 triangles).

    The same steps as the kernel and its range coder, inlined: every value
    stays below 2^49, so Python's integers round as the kernel's int64 do.
    ``probs`` is left as the kernel leaves it and, encoding, ``data`` holds the bytes.
    """
    from ._connectivity_rangecoder import (_MASK32, _P_MASK, _TOP, ADAPT_LIMIT, PROB_BITS, PROB_MIN,
                                           PROB_ONE)

    n = int(n_symbols)
    model = probs.tolist()
    out = [SYM_C] * n
    next_slot, count, stack = [0] * (3 * n + 3), [0] * (3 * n + 3), [0] * (n + 1)
    next_slot[0:3], count[0:3] = [1, 2, 0], [1, 1, 1]  # the dummy loop of _new_loops
    gate, n_slots, depth = 0, 3, 0
    n_data = data.shape[0]
    if decoding:
        stream = data.tolist()
        code, span, at, overrun = 0, _MASK32, 0, 0
        for _ in range(5):
            byte = stream[at] if at < n_data else 0
            overrun += at >= n_data
            at += 1
            code = ((code << 8) | byte) & _MASK32
    else:
        low, span, cache, cache_size, written = 0, _MASK32, 0, 1, []

        def shift_low(low, cache, cache_size):
            if low < 0xFF000000 or low > _MASK32:
                carry, temp = low >> 32, cache
                while True:
                    written.append((temp + carry) & 0xFF)
                    temp = 0xFF
                    cache_size -= 1
                    if cache_size == 0:
                        break
                cache = (low >> 24) & 0xFF
            return (low & 0x00FFFFFF) << 8, cache, cache_size + 1

    history = SYM_E * 6
    for k in range(n - 1, -1, -1):
        ctx = ((history * _COUNT_CAP + min(count[gate], _COUNT_CAP - 1)) * _COUNT_CAP
               + min(count[next_slot[gate]], _COUNT_CAP - 1)) * _N_NODES
        decisions = range(_N_NODES) if decoding else _DECISIONS.get(int(symbols[k]), _DECISIONS[SYM_S])
        noes = 0
        for decision in decisions:
            node, bit = (decision, None) if decoding else decision
            m = model[ctx + node]
            bound = (span >> PROB_BITS) * (m & _P_MASK)
            if decoding:
                bit = int(code >= bound)
                if bit:
                    code -= bound
                    span -= bound
                else:
                    span = bound
            elif bit:
                low += bound
                span -= bound
            else:
                span = bound
            p, seen = m & _P_MASK, m >> 16
            rate = min(seen + 2, ADAPT_LIMIT)
            p = p - p // rate if bit else p + (PROB_ONE - p) // rate
            model[ctx + node] = min(max(p, PROB_MIN), PROB_ONE - PROB_MIN) | (min(seen + 1, ADAPT_LIMIT) << 16)
            while span < _TOP:
                span = (span << 8) & _MASK32
                if decoding:
                    byte = stream[at] if at < n_data else 0
                    overrun += at >= n_data
                    at += 1
                    code = ((code << 8) | byte) & _MASK32
                else:
                    low, cache, cache_size = shift_low(low, cache, cache_size)
            if decoding:
                if not bit:
                    break
                noes += 1
        if decoding:
            sym = _BY_NOES[noes]
            if overrun > 8:
                probs[:] = model
                return np.array(out, dtype=np.int8), min(at, n_data), False
        else:
            sym = int(symbols[k])
        out[k] = sym
        history = (history * 5 + sym) % 25
        # _add_triangle
        p, tip = gate, next_slot[gate]
        if sym == SYM_S and depth == 0:
            sym = SYM_L  # no loop to merge with (not a valid traversal)
        if sym == SYM_C:
            after = next_slot[tip]
            count[p] += 1
            count[after] += 1
            next_slot[p] = after
        elif sym == SYM_L or sym == SYM_R:
            x = n_slots
            n_slots += 1
            count[x] = 1
            count[p] += 1
            count[tip] += 1
            next_slot[p] = x
            next_slot[x] = tip
            if sym == SYM_R:
                gate = x
        elif sym == SYM_E:
            stack[depth] = p
            depth += 1
            gate = n_slots
            next_slot[gate : gate + 3] = [gate + 1, gate + 2, gate]
            count[gate : gate + 3] = [1, 1, 1]
            n_slots += 3
        else:
            depth -= 1
            other = stack[depth]
            left = next_slot[other]
            count[other] += count[tip] + 1
            count[p] += 1
            count[left] += 1
            next_slot[other] = next_slot[tip]
            next_slot[p] = left
    probs[:] = model
    if decoding:
        return np.array(out, dtype=np.int8), min(at, n_data), True
    for _ in range(5):  # encoder_finish
        low, cache, cache_size = shift_low(low, cache, cache_size)
    data[: len(written)] = written
    return np.array(out, dtype=np.int8), len(written), True
