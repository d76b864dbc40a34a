"""The exponential-integrator tables of the simulator: matrix exponentials per phase and interval, packed flat."""

from __future__ import annotations

import numpy as np
import scipy.linalg

from codegen.model.plant import I_I, I_PR, N_STATES, Phase, PlantModel

__all__ = ["pack_tables", "sub_step_tables"]


def _expm_balanced(M: np.ndarray) -> np.ndarray:
    """expm(M) computed on the balanced matrix (entries span ~20 decades otherwise)."""
    Mb, (sc, _) = scipy.linalg.matrix_balance(M, permute=False, separate=True)
    return sc[:, None] * scipy.linalg.expm(Mb) / sc[None, :]


def sub_step_tables(model: PlantModel, h: float, m: int) -> tuple[np.ndarray, np.ndarray]:
    """PHI (2, m+1, 9, 9) and G (2, m+1, 5, 9) for the grid fractions j/m of a sub-step."""
    n = N_STATES
    for p in (0, 1):
        A = model.A_matrix(p)
        if (np.any(A[I_I, 1:] != 0) or np.any(A[1:, I_I] != 0) or np.any(model.input_vector[1:] != 0)
                or model.affine(p)[I_I] != 0 or model.force_vector[I_I] != 0):
            raise ValueError("the kernel assumes the solenoid current is linearly decoupled")
    S = model.state_scales
    PHI = np.zeros((2, m + 1, n, n))
    G = np.zeros((2, m + 1, 5, n))
    for p in (Phase.DISCHARGING, Phase.CHARGING):
        # Scaled states z / S make the entries of A reflect time constants
        # only; balancing then evens out what is left before expm.
        As = model.A_matrix(p) / S[:, None] * S[None, :]
        b = model.input_vector / S
        c = model.affine(p) / S
        e = model.force_vector / S
        PHI[p, 0] = np.eye(n)
        for j in range(1, m + 1):
            tau = h * j / m
            # Augmented system in normalised time σ = s/tau: constant inputs
            # for b and c, and a chain y0' = y1, y1' = y2 driving e, so that
            # the unit initial y_k gives the response to σ^k / k!.
            M = np.zeros((n + 5, n + 5))
            M[:n, :n] = As * tau
            M[:n, n] = b * tau
            M[:n, n + 1] = c * tau
            M[:n, n + 2] = e * tau
            M[n + 2, n + 3] = 1.0
            M[n + 3, n + 4] = 1.0
            E = _expm_balanced(M)
            PHI[p, j] = S[:, None] * E[:n, :n] / S[None, :]
            G[p, j, 0] = S * E[:n, n]
            G[p, j, 1] = S * E[:n, n + 1]
            G[p, j, 2] = S * E[:n, n + 2]
            G[p, j, 3] = S * E[:n, n + 3]
            G[p, j, 4] = 2.0 * S * E[:n, n + 4]
    # The current obeys its own linear ODE and enters the rest only through
    # F: make that structure exact so that the kernel may skip the zeros.
    PHI[:, :, 0, 1:] = 0.0
    PHI[:, :, 1:, 0] = 0.0
    G[:, :, 0, 1:] = 0.0
    G[:, :, 1:, 0] = 0.0
    return PHI, G


def _phase_difference(model: PlantModel) -> np.ndarray:
    """DIF[p] = P_R row of (A_p - A_q | c_p - c_q), q the other phase."""
    dif = np.zeros((2, N_STATES + 1))
    for p in (0, 1):
        dif[p, :N_STATES] = model.A_matrix(p)[I_PR] - model.A_matrix(1 - p)[I_PR]
        dif[p, N_STATES] = model.affine(p)[I_PR] - model.affine(1 - p)[I_PR]
    other = np.delete(np.arange(N_STATES), I_PR)
    for p in (0, 1):
        dA = model.A_matrix(p) - model.A_matrix(1 - p)
        if np.any(dA[other] != 0.0) or np.any((model.affine(p) - model.affine(1 - p))[other] != 0.0):
            raise ValueError("the phases must differ in the P_R equation only")
    return dif


def pack_tables(model: PlantModel, h: float, m: int, m2: int) -> np.ndarray:
    """The flat table array TAB of the kernels (its layout: :mod:`codegen.model.simulator_kernels`)."""
    blocks = []
    for hh, mm in ((h, m), (h / m, m2)):
        PHI, G = sub_step_tables(model, hh, mm)
        blocks.append(np.concatenate([PHI.reshape(2, mm + 1, 81), G.reshape(2, mm + 1, 45)], axis=2).ravel())
    p = model.params
    par = np.array([p.k_a, p.k_b, p.alpha, p.R])
    return np.ascontiguousarray(np.concatenate(blocks + [par, _phase_difference(model).ravel()]))
