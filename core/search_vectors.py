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


def _alignment(vector: ir.VectorType) -> int:
    """The alignment (bytes) of one element of ``vector``: all these vectors are promised."""
    return 8 if isinstance(vector.element, ir.DoubleType) else vector.element.width // 8


def _load(builder: ir.IRBuilder, data: ir.Value, index: ir.Value, vector: ir.VectorType) -> ir.Value:
    """The ``vector`` at element ``index`` of the array data pointer ``data`` (aligned to its element only)."""
    pointer = builder.bitcast(builder.gep(data, [index]), vector.as_pointer())
    return builder.load(pointer, align=_alignment(vector))


def _store(builder: ir.IRBuilder, value: ir.Value, data: ir.Value, index: ir.Value) -> None:
    """Store the vector ``value`` at element ``index`` of ``data``."""
    pointer = builder.bitcast(builder.gep(data, [index]), value.type.as_pointer())
    builder.store(value, pointer, align=_alignment(value.type))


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
    typingctx: Any, histograms: Any, first: Any, w: Any, thresholds: Any, remainders: Any, expected: Any,
    weights: Any, total: Any, block_zero: Any, usable: Any, numerators: Any,
) -> Any:
    """Slide a window of ``w`` columns along one block's column histograms (``histograms``[first …]), and add each
    window's part of its score's numerator, Σ_k min(c_k·Q, q_k·n), to ``numerators``[j] (float64; stored, not added,
    when ``block_zero`` is 1), for j < len(numerators). The column after the last window's must exist (the zero
    column); the counts, thresholds and weights stay in registers from window to window.

    c are the window's 32 lane counts (read as unsigned), Q = ``total`` and n = 2·``usable``[j], twice the window's
    usable pixels: block 0 stores them there (from its lane :data:`USABLE`), other blocks read them. A window of
    ``expected`` usable pixels (all of them) is summed as Q·Σ min(c_k, T_k) + Σ_{c_k > T_k} R_k from that count's
    ``thresholds`` T (the counts' dtype, compared as unsigned) and int32 ``remainders`` R (:func:`_terms`); any other
    directly, min(c_k·Q, q_k·n) with q the block's float64 ``weights``: every product and sum is an integer below
    2^53, so that float64 arithmetic is exact (and its sum may be taken in any order). Lanes of no model bin have
    T = R = q = 0.
    """
    signature = types.void(
        histograms, first, w, thresholds, remainders, expected, weights, total, block_zero, usable, numerators
    )

    def codegen(context: Any, builder: ir.IRBuilder, sig: Any, args: Any) -> Any:
        histograms_ty, _, _, thresholds_ty, remainders_ty, _, weights_ty, _, _, usable_ty, numerators_ty = sig.args
        histograms_data = _data(context, builder, histograms_ty, args[0])
        usable_data = _data(context, builder, usable_ty, args[9])
        numerator_array = context.make_array(numerators_ty)(context, builder, args[10])
        element = ir.IntType(histograms_ty.dtype.bitwidth)
        vector = ir.VectorType(element, LANES)
        double = ir.DoubleType()
        doubles = ir.VectorType(double, LANES)
        i64 = ir.IntType(64)
        index = args[1].type
        lanes, zero_index = ir.Constant(index, LANES), ir.Constant(index, 0)
        thresholds = _load(builder, _data(context, builder, thresholds_ty, args[3]), zero_index, vector)
        remainders = _load(builder, _data(context, builder, remainders_ty, args[4]), zero_index,
                           ir.VectorType(ir.IntType(32), LANES))
        weights = _load(builder, _data(context, builder, weights_ty, args[6]), zero_index, doubles)
        expected = builder.sext(args[5], i64) if args[5].type.width < 64 else args[5]
        total = builder.sext(args[7], i64) if args[7].type.width < 64 else args[7]
        total_d = builder.sitofp(total, double)
        zeroth = builder.icmp_signed("!=", args[8], ir.Constant(args[8].type, 0))
        running = cgutils.alloca_once(builder, vector)  # type: ignore[no-untyped-call]  # entry block: a register
        part = cgutils.alloca_once(builder, double)  # type: ignore[no-untyped-call]
        builder.store(ir.Constant(vector, None), running)
        with cgutils.for_range(builder, args[2]) as loop:
            column = builder.add(args[1], builder.mul(loop.index, lanes))
            builder.store(builder.add(builder.load(running), _load(builder, histograms_data, column, vector)), running)
        span = builder.mul(args[2], lanes)
        add = cgutils.get_or_insert_function(  # type: ignore[no-untyped-call]
            builder.module, ir.FunctionType(double, [double, doubles]), f"llvm.vector.reduce.fadd.v{LANES}f64"
        )
        with cgutils.for_range(builder, numerator_array.nitems) as loop:
            current = builder.load(running)
            pointer = builder.gep(usable_data, [loop.index])
            own = builder.extract_element(current, ir.Constant(ir.IntType(32), USABLE))
            own = builder.zext(own, i64) if element.width < 64 else own
            with builder.if_then(zeroth):
                builder.store(own, pointer)
            count = builder.load(pointer)
            with builder.if_else(builder.icmp_signed("==", count, expected)) as (all_usable, some_dark):
                with all_usable:
                    below, above = _terms(builder, current, thresholds, remainders)
                    builder.store(builder.sitofp(builder.add(builder.mul(below, total), above), double), part)
                with some_dark:
                    n = builder.sitofp(builder.mul(count, ir.Constant(i64, 2)), double)
                    bound = builder.fmul(weights, _splat(builder, n, doubles))
                    window = builder.fmul(builder.uitofp(current, doubles), _splat(builder, total_d, doubles))
                    smaller = builder.select(builder.fcmp_ordered("<", window, bound), window, bound)
                    builder.store(builder.call(add, [ir.Constant(double, 0.0), smaller], fastmath=("reassoc",)), part)
            numerator = builder.gep(numerator_array.data, [loop.index])
            value = builder.load(part)
            builder.store(builder.select(zeroth, value, builder.fadd(builder.load(numerator), value)), numerator)
            start = builder.add(args[1], builder.mul(loop.index, lanes))
            leaving = _load(builder, histograms_data, start, vector)
            entering = _load(builder, histograms_data, builder.add(start, span), vector)
            builder.store(builder.add(current, builder.sub(entering, leaving)), running)
        return context.get_dummy_value()

    return signature, codegen


# The intrinsics as they are called from njit code (mypy would take the typing context for a first argument).
move_rows = cast(Callable[..., None], _move_rows)
score_windows = cast(Callable[..., None], _score_windows)
