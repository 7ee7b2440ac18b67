"""The transformation models and the options that restrict them.

Examples
--------
>>> spec = ModelSpec.build("similarity", locked=("rx", "ry"))
>>> spec.free_parameters
('tx', 'ty', 'tz', 'rz', 'scale')
>>> spec.n_free, spec.min_points
(5, 2)
"""
from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .errors import InputError

MODELS = ("rigid", "similarity", "affine", "translation", "helmert2d", "site")
# the site calibration (geographic points onto a grid) is fitted by engine.site.fit_site:
# its horizontal adjustment is a helmert2d, its vertical one has a spec of its own
SITE = "site"
LOCKABLE = ("tx", "ty", "tz", "rx", "ry", "rz")
# the omega-phi-kappa names of the rotations every output shows: locked two at a time
# (as rotations are), either set of names leaves the same single-axis rotation
LOCK_ALIASES = {"omega": "rx", "phi": "ry", "kappa": "rz"}


def lock_names(items: Iterable[str]) -> tuple:
    """The parameters to lock, in order and once each, omega, phi and kappa read as rx,
    ry and rz.

    Raises
    ------
    InputError
        A name that cannot be locked.

    Examples
    --------
    >>> lock_names(["Omega", " phi", "tz", "rx"])
    ('rx', 'ry', 'tz')
    """
    names = [p.strip().lower() for p in items if p.strip()]
    bad = [p for p in names if p not in LOCKABLE and p not in LOCK_ALIASES]
    if bad:
        raise InputError(f"cannot lock {', '.join(map(repr, bad))}: lockable parameters are "
                         f"{', '.join(LOCKABLE)} (or omega, phi, kappa for rx, ry, rz)")
    return tuple(dict.fromkeys(LOCK_ALIASES.get(p, p) for p in names))

_BASE_PARAMETERS = {
    "translation": ("tx", "ty", "tz"),
    "rigid": ("tx", "ty", "tz", "rx", "ry", "rz"),
    "similarity": ("tx", "ty", "tz", "rx", "ry", "rz", "scale"),
    "helmert2d": ("tx", "ty", "rz", "scale"),
    "affine": tuple(f"a{i}{j}" for i in range(1, 4) for j in range(1, 4)) + ("tx", "ty", "tz"),
}


MAX_BUILT = 256  # specs kept by ModelSpec.build (each distinct model, scale and locks)


@dataclass(frozen=True)
class ModelSpec:
    """A model with its free parameters after locks and a fixed scale.

    Parameters
    ----------
    name : str
        One of :data:`MODELS`.
    fixed_scale : float or None
        Scale held at this value (a similarity with a known scale).
    locked : tuple of str
        Parameters held at zero: translations ``tx, ty, tz`` and rotations
        ``rx, ry, rz``. Rotations may be locked two at a time (leaving a
        rotation about the third axis only, as for a levelled instrument) or
        all three.
    """

    name: str
    fixed_scale: float | None = None
    locked: tuple = ()

    @classmethod
    def build(cls, name: str, fixed_scale: float | None = None, locked: Iterable[str] = ()
              ) -> ModelSpec:
        """Validate the combination and return the spec."""
        if name not in MODELS:
            raise InputError(f"unknown model {name!r}: choose one of {', '.join(MODELS)}")
        if name == SITE:
            raise InputError("the site model calibrates geographic points onto a grid: give "
                             "the measured points' CRS (setting measured_crs)",
                             hint=(("measured_crs", "EPSG:4937"),))
        locked = lock_names(locked)
        if name in ("affine", "translation") and any(p.startswith("r") for p in locked):
            raise InputError(f"the {name} model has no rotation angles to lock")
        if name == "affine" and locked:
            raise InputError("the affine model does not take locked parameters")
        if name == "helmert2d" and any(p in ("tz", "rx", "ry") for p in locked):
            raise InputError("helmert2d has only tx, ty and the plane rotation rz to lock")
        n_rot_locked = sum(p in locked for p in ("rx", "ry", "rz"))
        if name in ("rigid", "similarity") and n_rot_locked == 1:
            raise InputError("lock two rotation axes (leaving a rotation about the third only) "
                             "or all three, not one")
        if fixed_scale is not None:
            if name in ("rigid", "translation"):
                raise InputError(f"the {name} model has scale 1; use 'similarity' with a "
                                 "fixed scale")
            if name == "affine":
                raise InputError("the affine model has no single scale to fix")
            if not (np.isfinite(fixed_scale) and fixed_scale > 0):
                raise InputError(f"the fixed scale must be a positive number, got {fixed_scale}")
        spec = cls(name=name, fixed_scale=None if fixed_scale is None else float(fixed_scale),
                   locked=locked)
        if len(_BUILT) >= MAX_BUILT:
            _BUILT.clear()
        return _BUILT.setdefault(spec, spec)  # one instance per spec: its facts computed once

    @cached_property
    def free_parameters(self) -> tuple:
        """Names of the estimated parameters."""
        held = set(self.locked) | ({"scale"} if self.fixed_scale is not None else set())
        return tuple(p for p in _BASE_PARAMETERS[self.name] if p not in held)

    @cached_property
    def n_free(self) -> int:
        """Number of estimated parameters, ``u`` in ``3n - u``."""
        return len(self.free_parameters)

    @cached_property
    def dims(self) -> int:
        """Observed coordinates per point: 2 for helmert2d, else 3."""
        return 2 if self.name == "helmert2d" else 3

    @cached_property
    def estimates_scale(self) -> bool:
        return "scale" in self.free_parameters

    @cached_property
    def held_scale(self) -> float:
        """The scale a model keeps when it does not estimate one: the fixed scale, else 1."""
        return 1.0 if self.fixed_scale is None else self.fixed_scale

    @cached_property
    def locked_translation_axes(self) -> tuple:
        """Indices (0=X, 1=Y, 2=Z) of the translations held at zero."""
        return tuple(i for i, p in enumerate(("tx", "ty", "tz")) if p in self.locked)

    @cached_property
    def free_rotation_axes(self) -> tuple:
        """Indices (0=X, 1=Y, 2=Z) of the rotation axes that are estimated."""
        if self.name == "helmert2d":
            return (2,) if "rz" not in self.locked else ()
        if self.name in ("translation", "affine"):
            return ()
        return tuple(i for i, p in enumerate(("rx", "ry", "rz")) if p not in self.locked)

    @cached_property
    def min_points(self) -> int:
        """Fewest points that can determine the free parameters."""
        if self.name == "affine":
            return 4
        if self.name == "helmert2d":
            return 1 if self.n_free <= 2 else 2
        if len(self.free_rotation_axes) == 3:
            return 3
        return 1 if self.n_free <= 3 else 2


_BUILT: dict = {}  # ModelSpec.build's specs, each its own key
