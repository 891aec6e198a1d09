"""The objectives that rank substitutes and constructions (paper's equations, weights 1).

- Phi_subs(c) = phi'_shape(c) + phi_mat(c): joint shape score of the object (or of a
  construction's composite cloud) plus its material score;
- Phi_cons(T) = phi_shape(T) + phi_mat(T) + phi_att(T), with the independent shape
  score phi_shape = p(action | part) * p(handle | handle) and the action part's
  material;
- the joint variant Phi_cons(T) = Phi_subs(T) + phi_att(T).

Inputs are arrays over candidates; -inf (infeasible attachment) propagates.
"""

from __future__ import annotations

import numpy as np

from scorers.errors import InputError


def phi_subs(shape_joint: np.ndarray, material: np.ndarray) -> np.ndarray:
    """Phi_subs = phi'_shape + phi_mat, in (0, 2)."""
    return _add(shape_joint, material)


def phi_shape_independent(p_part: np.ndarray, p_handles: np.ndarray) -> np.ndarray:
    """phi_shape(a, h) = p(action | a) * prod_i p(handle | h_i); ``p_handles`` is (n, m-1)."""
    p_part = np.asarray(p_part, dtype=np.float64)
    p_handles = np.asarray(p_handles, dtype=np.float64)
    if p_handles.ndim == 1:
        p_handles = p_handles[:, None]
    if p_handles.shape[0] != p_part.shape[0]:
        raise InputError("p_part and p_handles must hold the same number of candidates")
    return p_part * p_handles.prod(axis=1)


def phi_cons(
    shape_independent: np.ndarray, material: np.ndarray, attachment: np.ndarray
) -> np.ndarray:
    """Phi_cons = phi_shape + phi_mat + phi_att, in (-1, 2) or -inf."""
    return _add(_add(shape_independent, material), attachment)


def phi_cons_joint(subs_composite: np.ndarray, attachment: np.ndarray) -> np.ndarray:
    """The joint variant: Phi_subs of the composite plus phi_att."""
    return _add(subs_composite, attachment)


def _add(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    left, right = np.asarray(left, dtype=np.float64), np.asarray(right, dtype=np.float64)
    if left.shape != right.shape:
        raise InputError(f"objective terms disagree in shape: {left.shape} vs {right.shape}")
    if np.isnan(left).any() or np.isnan(right).any():
        raise InputError("objective terms contain NaN")
    return left + right
