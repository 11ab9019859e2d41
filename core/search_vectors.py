"""The window search's inner loops as explicit 32-lane vector code (numba intrinsics emitting LLVM IR).

:mod:`core.window_search` keeps a window's counts of up to 31 model bins, and of its usable pixels, in one vector of
32 lanes (int16, one 512-bit register; int32 for windows of 2^16 pixels or more). numba leaves LLVM's SLP vectoriser
off, so a fixed 32-lane loop written in Python is fully unrolled into scalar code, and a loop with a run-time trip
count pays its set-up per window; a running count carried by a numba loop goes through memory. These intrinsics are
called from njit code like functions and compile into it.

Layout: a block's column histograms are 32-lane rows, one per column of the strip, then one zero row; window counts
the same, one row per window. Counts are held in the arrays' integer dtype and may wrap in lanes nobody reads; the
counts that are read (at most w·h) are read as unsigned.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

LANES = 32
#: The lane of block 0 that counts a window's usable (non-dark) pixels.
USABLE = 31


def _load(builder: ir.IRBuilder, data: ir.Value, index: ir.Value, vector: ir.VectorType) -> ir.Value:
    """The ``vector`` at element ``index`` of the array data pointer ``data`` (aligned to its element only)."""
    pointer = builder.bitcast(builder.gep(data, [index]), vector.as_pointer())
    return builder.load(pointer, align=vector.element.width // 8)


def _store(builder: ir.IRBuilder, value: ir.Value, data: ir.Value, index: ir.Value) -> None:
    """Store the vector ``value`` at element ``index`` of ``data``."""
    pointer = builder.bitcast(builder.gep(data, [index]), value.type.as_pointer())
    builder.store(value, pointer, align=value.type.element.width // 8)


def _splat(builder: ir.IRBuilder, value: ir.Value, vector: ir.VectorType) -> ir.Value:
    """``value`` in every lane of ``vector``."""
    single = builder.insert_element(ir.Constant(vector, None), value, ir.Constant(ir.IntType(32), 0))
    return builder.shuffle_vector(single, single, ir.Constant(ir.VectorType(ir.IntType(32), LANES), None))


def _data(context: Any, builder: ir.IRBuilder, array_type: types.Array, value: ir.Value) -> ir.Value:
    """The data pointer of a numba array value."""
    return context.make_array(array_type)(context, builder, value).data


def _terms(builder: ir.IRBuilder, counts: ir.Value, thresholds: ir.Value, remainders: ir.Value) -> list[ir.Value]:
    """[Σ_k min(c_k, T_k), Σ_{c_k > T_k} R_k] as int64, for counts and thresholds of the same integer type (compared
    as unsigned) and int32 remainders. The minima of 16-bit lanes are summed in pairs within 32-bit lanes first (a
    mask and a shift, not a widening shuffle)."""
    i32 = ir.IntType(32)
    low = builder.select(builder.icmp_unsigned("<", counts, thresholds), counts, thresholds)
    if counts.type.element.width == 16:
        pairs = builder.bitcast(low, ir.VectorType(i32, LANES // 2))
        low = builder.add(builder.and_(pairs, ir.Constant(pairs.type, [0xFFFF] * (LANES // 2))),
                          builder.lshr(pairs, ir.Constant(pairs.type, [16] * (LANES // 2))))
    above = builder.icmp_unsigned(">", counts, thresholds)
    high = builder.select(above, remainders, ir.Constant(remainders.type, None))
    sums = []
    for v in (low, high):
        add = cgutils.get_or_insert_function(  # type: ignore[no-untyped-call]
            builder.module, ir.FunctionType(i32, [v.type]), f"llvm.vector.reduce.add.v{v.type.count}i32"
        )
        sums.append(builder.sext(builder.call(add, [v]), ir.IntType(64)))
    return sums


@intrinsic
def _move_rows(
    typingctx: Any, histograms: Any, first: Any, leaving: Any, entering: Any, remove: Any, columns: Any, changes: Any,
    bins: Any,
) -> Any:
    """Move one block's column histograms ``histograms``[first + c·32 …] (c < len(columns)) down a row: add the
    pixels of the bin row ``entering`` (W, 2) int16 at image ``columns``[c] and, if ``remove`` is 1, subtract those
    of ``leaving``. A pixel with r bin r and g bin B + g' (B = ``bins``) adds the 32-lane row (r + 1)·(B + 1) + g' + 1
    of ``changes`` (its bins' lanes in this block, and the usable lane); a dark one adds row 0 (zeros).

    One vector load a pixel and one read-modify-write a column: scalar increments (three a pixel) cost 3×, and
    one-hot lanes built by broadcast and compare 2× (one port does both).
    """
    signature = types.void(histograms, first, leaving, entering, remove, columns, changes, bins)

    def codegen(context: Any, builder: ir.IRBuilder, sig: Any, args: Any) -> Any:
        histograms_ty, _, leaving_ty, entering_ty, _, columns_ty, changes_ty, _ = sig.args
        histograms_data = _data(context, builder, histograms_ty, args[0])
        leaving_data = _data(context, builder, leaving_ty, args[2])
        entering_data = _data(context, builder, entering_ty, args[3])
        column_array = context.make_array(columns_ty)(context, builder, args[5])
        changes_data = _data(context, builder, changes_ty, args[6])
        vector = ir.VectorType(ir.IntType(histograms_ty.dtype.bitwidth), LANES)
        index = args[1].type
        lanes, one, zero = ir.Constant(index, LANES), ir.Constant(index, 1), ir.Constant(index, 0)
        n_bins = args[7]
        row_length = builder.add(n_bins, one)

        def change(row: ir.Value, x: ir.Value) -> ir.Value:
            pixel = builder.mul(x, ir.Constant(index, 2))
            r = builder.sext(builder.load(builder.gep(row, [pixel])), index)
            g = builder.sext(builder.load(builder.gep(row, [builder.add(pixel, one)])), index)
            g_row = builder.select(builder.icmp_signed("<", g, zero), zero, builder.add(builder.sub(g, n_bins), one))
            pair = builder.add(builder.mul(builder.add(r, one), row_length), g_row)
            return _load(builder, changes_data, builder.mul(pair, lanes), vector)

        keep = _splat(builder, builder.trunc(builder.neg(args[4]), vector.element), vector)  # all ones, or zeros
        with cgutils.for_range(builder, column_array.nitems) as loop:
            x = builder.load(builder.gep(column_array.data, [loop.index]))
            moved = builder.sub(change(entering_data, x), builder.and_(change(leaving_data, x), keep))
            offset = builder.add(args[1], builder.mul(loop.index, lanes))
            moved = builder.add(_load(builder, histograms_data, offset, vector), moved)
            _store(builder, moved, histograms_data, offset)
        return context.get_dummy_value()

    return signature, codegen


@intrinsic
def _score_windows(
    typingctx: Any, histograms: Any, first: Any, w: Any, counts: Any, thresholds: Any, remainders: Any, total: Any,
    block_zero: Any, numerators: Any,
) -> Any:
    """Slide a window of ``w`` columns along one block's column histograms (``histograms``[first …]) and score it
    with ``thresholds`` and ``remainders``; return the fewest usable pixels of any window (lane :data:`USABLE`,
    meaningful in block 0).

    For window j < len(counts) / 32: ``counts``[j·32 …] = its 32 lane counts, and its part of the score's numerator,
    Q·Σ_k min(c_k, T_k) + Σ_{c_k > T_k} R_k (Q = ``total``; T the first 32 of ``thresholds``, of the counts' dtype,
    compared as unsigned; R the first 32 int32 ``remainders``), is stored in ``numerators``[j] when ``block_zero`` is
    1 and added to it otherwise. The column after the last window's must exist (the zero column). Counts, T and R
    stay in registers from window to window.
    """
    signature = types.int64(histograms, first, w, counts, thresholds, remainders, total, block_zero, numerators)

    def codegen(context: Any, builder: ir.IRBuilder, sig: Any, args: Any) -> Any:
        histograms_ty, _, _, counts_ty, thresholds_ty, remainders_ty, _, _, numerators_ty = sig.args
        histograms_data = _data(context, builder, histograms_ty, args[0])
        count_array = context.make_array(counts_ty)(context, builder, args[3])
        numerators_data = _data(context, builder, numerators_ty, args[8])
        element = ir.IntType(histograms_ty.dtype.bitwidth)
        vector = ir.VectorType(element, LANES)
        i64 = ir.IntType(64)
        zero_index = ir.Constant(args[1].type, 0)
        thresholds = _load(builder, _data(context, builder, thresholds_ty, args[4]), zero_index, vector)
        remainders = _load(builder, _data(context, builder, remainders_ty, args[5]), zero_index,
                           ir.VectorType(ir.IntType(32), LANES))
        total, block_zero = (builder.sext(a, i64) if a.type.width < 64 else a for a in (args[6], args[7]))
        lanes = ir.Constant(args[1].type, LANES)
        running = cgutils.alloca_once(builder, vector)  # type: ignore[no-untyped-call]  # entry block: a register
        builder.store(ir.Constant(vector, None), running)
        with cgutils.for_range(builder, args[2]) as loop:
            column = builder.add(args[1], builder.mul(loop.index, lanes))
            builder.store(builder.add(builder.load(running), _load(builder, histograms_data, column, vector)), running)
        fewest = cgutils.alloca_once(builder, vector)  # type: ignore[no-untyped-call]
        builder.store(ir.Constant(vector, [(1 << element.width) - 1] * LANES), fewest)
        span = builder.mul(args[2], lanes)
        with cgutils.for_range(builder, builder.udiv(count_array.nitems, lanes)) as loop:
            offset = builder.mul(loop.index, lanes)
            current = builder.load(running)
            _store(builder, current, count_array.data, offset)
            smaller = builder.icmp_unsigned("<", current, builder.load(fewest))
            builder.store(builder.select(smaller, current, builder.load(fewest)), fewest)
            below, above = _terms(builder, current, thresholds, remainders)
            part = builder.add(builder.mul(below, total), above)
            numerator = builder.gep(numerators_data, [loop.index])
            with builder.if_else(builder.icmp_signed("!=", block_zero, ir.Constant(i64, 0))) as (zeroth, later):
                with zeroth:
                    builder.store(part, numerator)
                with later:
                    builder.store(builder.add(builder.load(numerator), part), numerator)
            start = builder.add(args[1], offset)
            leaving = _load(builder, histograms_data, start, vector)
            entering = _load(builder, histograms_data, builder.add(start, span), vector)
            builder.store(builder.add(current, builder.sub(entering, leaving)), running)
        usable = builder.extract_element(builder.load(fewest), ir.Constant(ir.IntType(32), USABLE))
        return builder.zext(usable, i64) if element.width < 64 else usable

    return signature, codegen


@intrinsic
def _block_terms(typingctx: Any, counts: Any, offset: Any, thresholds: Any, remainders: Any) -> Any:
    """(Σ_k min(c_k, T_k), Σ_{c_k > T_k} R_k) as int64 over one block's 32 lanes: c = ``counts``[offset + k], T the
    first 32 of ``thresholds`` (the counts' dtype; both read as unsigned), R the first 32 int32 of ``remainders``."""
    signature = types.UniTuple(types.int64, 2)(counts, offset, thresholds, remainders)  # type: ignore[no-untyped-call]

    def codegen(context: Any, builder: ir.IRBuilder, sig: Any, args: Any) -> Any:
        counts_ty, _, thresholds_ty, remainders_ty = sig.args
        lanes_ty = ir.VectorType(ir.IntType(32), LANES)
        zero = ir.Constant(args[1].type, 0)
        vector = ir.VectorType(ir.IntType(counts_ty.dtype.bitwidth), LANES)
        counts = _load(builder, _data(context, builder, counts_ty, args[0]), args[1], vector)
        thresholds = _load(builder, _data(context, builder, thresholds_ty, args[2]), zero, vector)
        remainders = _load(builder, _data(context, builder, remainders_ty, args[3]), zero, lanes_ty)
        return context.make_tuple(builder, sig.return_type, _terms(builder, counts, thresholds, remainders))

    return signature, codegen


# The intrinsics as they are called from njit code (mypy would take the typing context for a first argument).
move_rows = cast(Callable[..., None], _move_rows)
score_windows = cast(Callable[..., int], _score_windows)
block_terms = cast(Callable[..., tuple[int, int]], _block_terms)
