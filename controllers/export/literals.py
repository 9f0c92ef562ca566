"""C literals of the generated tables: float32 values that round-trip, arrays, macros."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from controllers.export.common import ExportError


def c_float(v: float) -> str:
    """A float32 C literal that is exactly ``float32(v)`` (9 significant digits round-trip)."""
    x = float(np.float32(v))
    if not math.isfinite(x):
        raise ExportError(f"a controller parameter is not finite in float32: {v!r}")
    text = f"{x:.9g}"
    if "e" not in text and "." not in text:
        text += ".0"
    return text + "f"


def c_array(name: str, ctype: str, values: ArrayLike, *, comment: str = "") -> str:
    """``static const ctype name[..][..] = {...};`` of an array (float32 or integer)."""
    a = np.asarray(values)
    if ctype == "float":
        fmt = c_float
    elif ctype == "int64_t":
        fmt = lambda v: f"{int(v)}LL"  # noqa: E731
    else:
        fmt = lambda v: str(int(v))  # noqa: E731

    def body(x: np.ndarray, indent: int) -> str:
        if x.ndim == 1:
            return "{" + ", ".join(fmt(v) for v in x) + "}"
        pad = " " * (indent + 4)
        inner = (",\n" + pad).join(body(s, indent + 4) for s in x)
        return "{\n" + pad + inner + "\n" + " " * indent + "}"

    dims = "".join(f"[{d}]" for d in a.shape)
    lead = f"/* {comment} */\n" if comment else ""
    return f"{lead}static const {ctype} {name}{dims} = {body(a, 0)};\n"


def c_scalar(name: str, value: float, *, comment: str = "") -> str:
    """``#define name (float literal)`` of a float32 constant (:func:`c_float`), with an
    optional C comment."""
    tail = f" /* {comment} */" if comment else ""
    return f"#define {name} ({c_float(value)}){tail}\n"


def c_define(name: str, value: int | str, *, comment: str = "") -> str:
    """``#define name value`` of an integer or a verbatim C token, with an optional C comment."""
    tail = f" /* {comment} */" if comment else ""
    return f"#define {name} {value}{tail}\n"
