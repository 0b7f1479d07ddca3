"""NumPy/torch dispatch and argument checks shared by the physics functions.

Every physics function takes NumPy arrays, torch tensors or Python numbers and
returns the kind it was given: torch if any argument is a tensor (on that
tensor's device, in its floating dtype), NumPy float64/complex128 otherwise.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from tpmvs.errors import InputError


def is_torch(x: Any) -> bool:
    """True for a ``torch.Tensor`` (checked without importing torch)."""
    return type(x).__module__.startswith("torch")


def namespace(*xs: Any) -> Any:
    """``torch`` if any of ``xs`` is a tensor, else ``numpy``."""
    for x in xs:
        if is_torch(x):
            import torch

            return torch
    return np


def is_complex(x: Any) -> bool:
    if is_torch(x):
        return x.is_complex()
    return bool(np.iscomplexobj(x))


def coerce(*xs: Any) -> list[Any]:
    """All of ``xs`` as arrays of one kind (see the module docstring).

    Complex inputs stay complex (``complex64`` beside ``float32`` tensors).
    """
    ref = next((x for x in xs if is_torch(x)), None)
    if ref is None:
        return [np.asarray(x, dtype=np.complex128 if is_complex(x) else np.float64) for x in xs]
    import torch

    real = ref.dtype if ref.dtype.is_floating_point else torch.get_default_dtype()
    if ref.is_complex():
        real = ref.real.dtype
    cplx = torch.complex64 if real == torch.float32 else torch.complex128
    out = []
    for x in xs:
        dtype = cplx if is_complex(x) else real
        out.append(torch.as_tensor(x, dtype=dtype, device=ref.device))
    return out


def stack(xs: list[Any], axis: int = -1) -> Any:
    """``np.stack`` / ``torch.stack`` after broadcasting the parts together."""
    if any(is_torch(x) for x in xs):
        import torch

        xs = torch.broadcast_tensors(*coerce(*xs))
        return torch.stack(xs, dim=axis)
    return np.stack(np.broadcast_arrays(*xs), axis=axis)


def check_finite(name: str, x: Any) -> None:
    """Raise ``InputError(name)`` if ``x`` holds NaN or infinity."""
    bad = ~namespace(x).isfinite(x)
    if bool(bad.any()):
        raise InputError(name, f"has {int(bad.sum())} non-finite value(s)")


def check_positive(name: str, x: Any, what: str = "") -> None:
    """Raise ``InputError(name)`` unless ``x`` is finite and > 0 everywhere."""
    check_finite(name, x)
    if bool((x <= 0).any()):
        raise InputError(name, f"must be > 0{what}, got min {float(x.min()):g}")


def check_eta(eta: Any) -> None:
    """Refractive index: real part > 0 and, if complex, imaginary part ≥ 0."""
    if is_complex(eta):
        xp = namespace(eta)
        check_finite("eta", xp.real(eta))
        check_finite("eta", xp.imag(eta))
        if bool((xp.real(eta) <= 0).any()):
            raise InputError("eta", "real part must be > 0")
        if bool((xp.imag(eta) < 0).any()):
            raise InputError("eta", "imaginary part (extinction κ) must be ≥ 0")
    else:
        check_positive("eta", eta, " (relative refractive index)")


def check_broadcast(**named: Any) -> None:
    """Raise ``InputError`` naming the arguments whose shapes do not broadcast."""
    shapes = {k: tuple(np.shape(v)) for k, v in named.items()}
    try:
        np.broadcast_shapes(*shapes.values())
    except ValueError:
        desc = ", ".join(f"{k} {v}" for k, v in shapes.items())
        raise InputError(", ".join(shapes), f"shapes do not broadcast: {desc}") from None
