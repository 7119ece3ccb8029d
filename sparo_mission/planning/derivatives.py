"""IPOPT's derivatives of the perching NLP, assembled from the OCP's stage functions.

`stagewise_functions(ocp)` differentiates each stage function of `ocp.PerchingOcp` once (SX) and
assembles the gradient, the constraint Jacobian (block rows [.. J_z(k) J_y(k) ..]) and the exact,
block-diagonal Hessian of the Lagrangian over the N stages: the solver builds in ~0.3 s instead of
~1.8 s for CasADi's flat symbolic Hessian, with identical iterates. With a compile directory the
stage derivatives (and the 100 Hz sampler's step and tip/thrust outputs) come from one C library
compiled and cached by codegen.py.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from .codegen import compile_functions
from .model import NX
from .ocp import PerchingOcp


@dataclass(frozen=True)
class StagewiseDerivatives:
    """The MX NLP for IPOPT's function evaluations, the user derivatives (signatures as CasADi's
    IPOPT interface expects them), and the sampler's functions from the same (compiled) source."""

    nlp: dict
    grad_f: ca.Function
    jac_g: ca.Function
    hess_lag: ca.Function
    step: ca.Function          # model step, compiled when `library` is set
    tip_thrust: ca.Function    # (tip, thrust) of a state, compiled when `library` is set
    library: str | None        # the cached shared library, None: CasADi's SX virtual machine


def stagewise_functions(ocp: PerchingOcp, compile_dir: str | None = None) -> StagewiseDerivatives:
    """The MX NLP and IPOPT's grad_f, jac_g, hess_lag, assembled from `ocp`'s per-stage SX derivatives.

    Signatures as CasADi's IPOPT interface expects: grad_f(x, p) -> (f, grad_f),
    jac_g(x, p) -> (g, jac_g), hess_lag(x, p, lam_f, lam_g) -> triu(Hessian of the Lagrangian).
    With compile_dir, the stage functions are C-generated, compiled once (gcc -O1) into a shared
    library cached in compile_dir under the hash of the generated code, and loaded from there
    (measured: ~5x faster evaluation than CasADi's SX virtual machine).
    """
    N, NZ, NY = ocp.N, ocp.stage, NX + 1
    s = ocp._sym
    z, y, zN, par, data = s["z"], s["y"], s["zN"], s["par"], s["data"]
    sig = ca.SX.sym("sigma")
    lam0, lamk, lamN = ca.SX.sym("l0", ocp.ng0), ca.SX.sym("lk", ocp.ngk), ca.SX.sym("lN", ocp.ngN)
    C, CN, G0, G, GN = (f(*a) for f, a in ((ocp.C, (z, par, data)), (ocp.CN, (zN, par)),
                                           (ocp.G0, (z, y, par)), (ocp.G, (z, y, par)), (ocp.GN, (zN, par))))
    dC = ca.Function("dC", [z, par, data], [C, ca.gradient(C, z)])
    dCN = ca.Function("dCN", [zN, par], [CN, ca.gradient(CN, zN)])
    jG0 = ca.Function("jG0", [z, y, par], [G0, ca.jacobian(G0, z), ca.jacobian(G0, y)])
    jG = ca.Function("jG", [z, y, par], [G, ca.jacobian(G, z), ca.jacobian(G, y)])
    jGN = ca.Function("jGN", [zN, par], [GN, ca.jacobian(GN, zN)])
    # the gaps are linear in y, so the Lagrangian's Hessian has only z-z blocks
    hG0 = ca.Function("hG0", [z, y, par, data, sig, lam0],
                      [ca.triu(ca.hessian(sig * C + ca.dot(lam0, G0), z)[0])])
    hG = ca.Function("hG", [z, y, par, data, sig, lamk],
                     [ca.triu(ca.hessian(sig * C + ca.dot(lamk, G), z)[0])])
    hGN = ca.Function("hGN", [zN, par, sig, lamN], [ca.triu(ca.hessian(sig * CN + ca.dot(lamN, GN), zN)[0])])

    library = None
    step_fast, tip_thrust_fast = ocp.fun["step"], ocp.tip_thrust
    if compile_dir is not None:
        # the derivative functions (where the time goes) are compiled; f and g stay SX so that CasADi
        # can still differentiate the NLP where it wants to (e.g. for lam_p)
        funcs = [dC, dCN, jG0, jG, jGN, hG0, hG, hGN]
        library = compile_functions(funcs + [ocp.fun["step"], ocp.tip_thrust], compile_dir)
        dC, dCN, jG0, jG, jGN, hG0, hG, hGN = (ca.external(f.name(), library) for f in funcs)
        # the 100 Hz sampler's integrator and outputs, from the same library
        step_fast = ca.external("step", library)
        tip_thrust_fast = ca.external("tip_thrust", library)
    C_f, CN_f, G0_f, G_f, GN_f = ocp.C, ocp.CN, ocp.G0, ocp.G, ocp.GN

    x = ca.MX.sym("x", ocp.n_w)
    p = ca.MX.sym("p", ocp.n_par)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", ocp.n_g)
    Zm = ca.reshape(x[: N * NZ], NZ, N)
    ZNm = x[N * NZ:]
    Ym = ca.horzcat(Zm[0:NY, 1:], ZNm)                       # y_{k+1} for k = 0..N-1
    D = ca.DM(ocp.stage_data)
    M = N - 1
    Pm = ca.repmat(p, 1, M)
    # objective and gradient
    fk, gk = dC.map(N)(Zm, ca.repmat(p, 1, N), D)
    fN, gN = dCN(ZNm, p)
    f = ca.sum2(fk) + fN
    grad = ca.vertcat(ca.vec(gk), gN)
    # constraints and Jacobian (block rows [.. J_z(k) J_y(k) ..])
    g0, Jz0, Jy0 = jG0(Zm[:, 0], Ym[:, 0], p)
    gk_, Jzk, Jyk = jG.map(M)(Zm[:, 1:], Ym[:, 1:], Pm)
    gN_, JzN = jGN(ZNm, p)
    g = ca.vertcat(g0, ca.vec(gk_), gN_)
    Jz = [Jz0] + ca.horzsplit(Jzk, NZ)
    Jy = [Jy0] + ca.horzsplit(Jyk, NY)
    rows = []
    for k in range(N):
        left, right = k * NZ, ocp.n_w - (k * NZ + NZ + NY)
        blocks = ([ca.MX(Jz[k].shape[0], left)] if left else []) + [Jz[k], Jy[k]] + \
                 ([ca.MX(Jz[k].shape[0], right)] if right else [])
        rows.append(ca.horzcat(*blocks))
    rows.append(ca.horzcat(ca.MX(ocp.ngN, N * NZ), JzN))
    jac = ca.vertcat(*rows)
    # Hessian of the Lagrangian: block diagonal
    l0 = lam_g[: ocp.ng0]
    lk = ca.reshape(lam_g[ocp.ng0: ocp.ng0 + M * ocp.ngk], ocp.ngk, M)
    lN = lam_g[ocp.ng0 + M * ocp.ngk:]
    H0 = hG0(Zm[:, 0], Ym[:, 0], p, D[:, 0], lam_f, l0)
    Hk = hG.map(M)(Zm[:, 1:], Ym[:, 1:], Pm, D[:, 1:], ca.repmat(lam_f, 1, M), lk)
    HN = hGN(ZNm, p, lam_f, lN)
    hess = ca.diagcat(H0, *ca.horzsplit(Hk, NZ), HN)
    # f and g for IPOPT's function evaluations, without the derivative outputs
    f_only = ca.sum2(C_f.map(N)(Zm, ca.repmat(p, 1, N), D)) + CN_f(ZNm, p)
    g_only = ca.vertcat(G0_f(Zm[:, 0], Ym[:, 0], p), ca.vec(G_f.map(M)(Zm[:, 1:], Ym[:, 1:], Pm)),
                        GN_f(ZNm, p))
    return StagewiseDerivatives(
        nlp={"x": x, "p": p, "f": f_only, "g": g_only},
        grad_f=ca.Function("nlp_grad_f", [x, p], [f, grad], ["x", "p"], ["f", "grad_f_x"]),
        jac_g=ca.Function("nlp_jac_g", [x, p], [g, jac], ["x", "p"], ["g", "jac_g_x"]),
        hess_lag=ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [hess],
                             ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
        step=step_fast, tip_thrust=tip_thrust_fast, library=library,
    )
