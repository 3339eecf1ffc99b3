"""Views of a flat buffer inside compiled code, without numba's per-view costs.

The online steps (:mod:`softprio.rollout.step`) receive a controller as a few flat buffers and cut them into some
thirty arrays on every call. Numba's own ``buf[o : o + m].reshape(shape)`` costs about 45 ns a view (the reshape
is a call into a generic C helper) plus a reference count taken and released per view: for the KUKA's two-task step
that was 2.3 µs of a 4.1 µs call. :func:`view` builds the same C-contiguous array from the buffer's data pointer,
offset and shape directly, and leaves it *untracked* (no reference count): it is valid while the buffer lives, which
the caller guarantees by holding the buffer for the whole call. A view must therefore never outlive the call: not
be returned to Python or stored (the online steps' inlined helpers return views into the step itself, which is safe).

There is no bounds check: the caller walks its buffers with the sizes it packed them with and compares the end
offset against the buffer's length (see :func:`softprio.rollout.step.online_step`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

from numba import types
from numba.core import cgutils
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array


@intrinsic
def _view(typingctx: Any, buf: Any, offset: Any, shape: Any) -> Any:  # pragma: no cover - runs compiled
    """``buf[offset : offset + prod(shape)].reshape(shape)`` for a 1-D C-contiguous array ``buf``, an integer
    ``offset`` (in elements) and an integer or a tuple of integers ``shape``, as an untracked view (see the module
    docstring): same dtype, C order, writeable if ``buf`` is."""
    if not (isinstance(buf, types.Array) and buf.ndim == 1 and buf.layout == "C"):
        return None
    if not isinstance(offset, types.Integer):
        return None
    if isinstance(shape, types.Integer):
        nd = 1
    elif isinstance(shape, types.UniTuple) and isinstance(shape.dtype, types.Integer):
        nd = shape.count
    else:
        return None
    result = buf.copy(ndim=nd, layout="C")
    sig = result(buf, offset, shape)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        buf_value, offset_value, shape_value = args
        intp = context.get_value_type(types.intp)
        src = make_array(signature.args[0])(context, builder, buf_value)
        dst = make_array(signature.return_type)(context, builder)
        dims = [shape_value] if nd == 1 else cgutils.unpack_tuple(builder, shape_value, nd)
        dims = [context.cast(builder, d, signature.args[2] if nd == 1 else signature.args[2].dtype, types.intp)
                for d in dims]
        start = context.cast(builder, offset_value, signature.args[1], types.intp)
        strides = [src.itemsize] * nd
        for d in range(nd - 2, -1, -1):
            strides[d] = builder.mul(strides[d + 1], dims[d + 1])
        data = builder.gep(src.data, [start])
        populate_array(dst, data=data, shape=[builder.bitcast(d, intp) for d in dims], strides=strides,
                       itemsize=src.itemsize, meminfo=None, parent=None)
        return dst._getvalue()

    return sig, codegen


#: ``view(buf, offset, shape)``, callable from compiled code only (see :func:`_view`).
view = cast("Callable[[Any, int, Any], Any]", _view)
