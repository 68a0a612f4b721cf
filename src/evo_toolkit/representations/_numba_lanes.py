"""An explicit 8-lane float64 accumulation for the normalisation statistics (a numba intrinsic).

:mod:`~evo_toolkit.representations._normstats` defines the statistics of a slab as eight interleaved
float64 lanes (voxel ``i`` to lane ``i % 8``), each summed in index order. Written as eight scalar
accumulators, numba compiles that loop to scalar code: its LLVM pipeline leaves the SLP vectoriser
off (``NUMBA_SLP_VECTORIZE=0``), and the loop vectoriser may not reorder a floating-point sum. This
intrinsic states the eight lanes as one LLVM ``<8 x double>`` vector instead, so the loop is vector
code on every target (two AVX2 registers, one AVX-512 register, four SSE registers) and the sums are
the same, in the same order, on all of them. It is about 4-5x faster than the scalar loop on an AVX2
core and changes no value.

numba's on-disk cache checks only the source file of a cached function, not the files it calls into:
a change here needs a change of ``_numba_impl.py`` too (or a cleared ``__pycache__``) to take effect
in the cached kernels.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

LANES = 8


@intrinsic
def lanes8(typingctx, a, lo, rows):  # noqa: ANN001, ANN201, ARG001
    """Per-lane non-zero count, sums and sums of squares of ``a[lo : lo + 8 * rows]``.

    Args (inside numba code):
        a: 1-D C-contiguous float32 array.
        lo: first element (int64).
        rows: groups of 8 consecutive elements (int64); element ``lo + 8 * r + j`` goes to lane ``j``.
            Not bounds-checked: the caller guarantees ``0 <= lo`` and ``lo + 8 * rows <= a.size``.

    Returns:
        ``(count, sums, squares)``: int64 number of elements ``!= 0`` (NaN counts, as in ``v != 0``),
        and two 8-tuples of float64: lane ``j``'s ``sum(v)`` and ``sum(v * v)``, each accumulated from
        0.0 in index order. The float64 square of a float32 value is exact.
    """
    if not (isinstance(a, types.Array) and a.dtype == types.float32 and a.ndim == 1 and a.layout == "C"):
        return None
    lane_tuple = types.UniTuple(types.float64, LANES)
    sig = types.Tuple((types.int64, lane_tuple, lane_tuple))(a, types.int64, types.int64)

    def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        lo, rows = args[1], args[2]
        i64, i32 = ir.IntType(64), ir.IntType(32)
        f32x8 = ir.VectorType(ir.FloatType(), LANES)
        f64x8 = ir.VectorType(ir.DoubleType(), LANES)
        i64x8 = ir.VectorType(i64, LANES)
        # accumulators as entry-block allocas: LLVM promotes them to vector registers (phi nodes)
        sums = cgutils.alloca_once_value(builder, ir.Constant(f64x8, [0.0] * LANES))
        squares = cgutils.alloca_once_value(builder, ir.Constant(f64x8, [0.0] * LANES))
        counts = cgutils.alloca_once_value(builder, ir.Constant(i64x8, [0] * LANES))
        first = builder.gep(data, [lo])
        with cgutils.for_range(builder, rows) as loop:
            at = builder.gep(first, [builder.mul(loop.index, ir.Constant(i64, LANES))])
            v = builder.load(builder.bitcast(at, f32x8.as_pointer()), align=4)
            d = builder.fpext(v, f64x8)
            builder.store(builder.fadd(builder.load(sums), d), sums)
            builder.store(builder.fadd(builder.load(squares), builder.fmul(d, d)), squares)
            nonzero = builder.fcmp_unordered("!=", v, ir.Constant(f32x8, [0.0] * LANES))
            builder.store(builder.add(builder.load(counts), builder.zext(nonzero, i64x8)), counts)

        def lane(vec, j):  # noqa: ANN001, ANN202
            return builder.extract_element(vec, ir.Constant(i32, j))

        c = builder.load(counts)
        count = lane(c, 0)
        for j in range(1, LANES):
            count = builder.add(count, lane(c, j))
        s, q = builder.load(sums), builder.load(squares)
        out = [
            count,
            context.make_tuple(builder, lane_tuple, [lane(s, j) for j in range(LANES)]),
            context.make_tuple(builder, lane_tuple, [lane(q, j) for j in range(LANES)]),
        ]
        return context.make_tuple(builder, signature.return_type, out)

    return sig, codegen
