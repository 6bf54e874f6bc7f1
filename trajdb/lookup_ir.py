"""Hand-written LLVM IR of the lookup's kernels: a prefetch hint and the eight channels of a node summed as
one vector (:func:`corner_sum`, bit for bit the plain loop's sums)."""

from __future__ import annotations

from llvmlite import ir
from llvmlite.binding import llvm_version_info
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from trajdb.lookup_layout import N_CHANNELS


# the intrinsic's name mangles the pointer type: opaque pointers from LLVM 15 on
_PREFETCH_NAME = "llvm.prefetch.p0" if llvm_version_info[0] >= 15 else "llvm.prefetch.p0i8"


@intrinsic
def prefetch(typingctx, arr, idx):
    """Prefetch the cache line of ``arr.flat[idx]`` (1-D C array) for reading."""
    if not isinstance(arr, types.Array) or arr.ndim != 1 or not isinstance(idx, types.Integer):
        return None
    sig = types.void(arr, idx)

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        ary = context.make_array(aryty)(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, aryty, ary, [args[1]], wraparound=False)
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32])
        fn = cgutils.get_or_insert_function(builder.module, fnty, _PREFETCH_NAME)
        builder.call(fn, [builder.bitcast(ptr, i8p), ir.Constant(i32, 0), ir.Constant(i32, 3),
                          ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def corner_sum(typingctx, flat, base, off, wc, n_c):
    """``sum_j wc[j] * table[base + off[j], :]`` over the corners j < n_c of nonzero weight (a corner of zero
    weight is skipped, so a NaN node there does not matter), the eight channels of a node as one vector:
    the same products and sums, in the same order, as eight scalar accumulators (bit for bit), in an
    eighth of the instructions.  ``flat``: the (n_nodes, 8) table as a 1-D array."""
    if not (isinstance(flat, types.Array) and flat.ndim == 1 and isinstance(off, types.Array)
            and isinstance(wc, types.Array)):
        return None
    ret = types.UniTuple(types.float64, N_CHANNELS)
    sig = ret(flat, base, off, wc, n_c)

    def codegen(context, builder, signature, args):
        flat_t, _, off_t, wc_t, _ = signature.args
        flat_a = context.make_array(flat_t)(context, builder, args[0])
        off_a = context.make_array(off_t)(context, builder, args[2])
        wc_a = context.make_array(wc_t)(context, builder, args[3])
        base, n = args[1], args[4]
        i64 = ir.IntType(64)
        i32 = ir.IntType(32)
        f64 = ir.DoubleType()
        v8 = ir.VectorType(f64, N_CHANNELS)
        acc = cgutils.alloca_once_value(builder, ir.Constant(v8, [0.0] * N_CHANNELS))
        with cgutils.for_range(builder, builder.sext(n, i64) if n.type.width < 64 else n) as loop:
            j = loop.index
            w = builder.load(builder.gep(wc_a.data, [j]))
            with builder.if_then(builder.fcmp_unordered("!=", w, ir.Constant(f64, 0.0))):
                o = builder.load(builder.gep(off_a.data, [j]))
                f = builder.mul(builder.add(base, o), ir.Constant(i64, N_CHANNELS))
                row = builder.load(builder.bitcast(builder.gep(flat_a.data, [f]), v8.as_pointer()), align=8)
                ws = builder.insert_element(ir.Constant(v8, ir.Undefined), w, ir.Constant(i32, 0))
                splat = ir.Constant(ir.VectorType(i32, N_CHANNELS), [0] * N_CHANNELS)
                ws = builder.shuffle_vector(ws, ir.Constant(v8, ir.Undefined), splat)
                builder.store(builder.fadd(builder.load(acc), builder.fmul(ws, row)), acc)
        total = builder.load(acc)
        return context.make_tuple(builder, ret, [builder.extract_element(total, ir.Constant(i32, c))
                                                 for c in range(N_CHANNELS)])

    return sig, codegen
