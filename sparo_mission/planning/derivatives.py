"""IPOPT's derivatives of the perching NLP, assembled from the OCP's stage functions.

`stagewise_functions(ocp)` differentiates each stage function of `ocp.PerchingOcp` once (SX) and
assembles the gradient, the constraint Jacobian (block rows [.. J_z(k) J_y(k) ..]) and the exact,
block-diagonal Hessian of the Lagrangian over the N stages: the solver builds in ~0.3 s instead of
~1.8 s for CasADi's flat symbolic Hessian, with identical iterates. With a compile directory the
stage derivatives (and the 100 Hz sampler's step and tip/thrust outputs) come from one C library
compiled and cached by codegen.py, and so do f and g themselves (`nlp_compiled`).

`fatrop_functions(sw)` gives the same derivatives in the signatures CasADi's FATROP interface asks
for (it takes them through the solver's function cache): FATROP then runs on the compiled stage
derivatives instead of CasADi's flat SX ones (no JIT: the flat Hessian of N = 40 stages took 5.6 min
to compile here).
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
    nlp_compiled: dict | None = None   # {x, p, f, g} with f and g from the library (not differentiable
                                       # by CasADi: only for solvers given every derivative)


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
        plain = [ocp.C, ocp.CN, ocp.G0, ocp.G, ocp.GN]
        library = compile_functions(funcs + plain + [ocp.fun["step"], ocp.tip_thrust], compile_dir)
        dC, dCN, jG0, jG, jGN, hG0, hG, hGN = (ca.external(f.name(), library) for f in funcs)
        compiled_fg = [ca.external(f.name(), library) for f in plain]
        # the 100 Hz sampler's integrator and outputs, from the same library
        step_fast = ca.external("step", library)
        tip_thrust_fast = ca.external("tip_thrust", library)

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
    def f_and_g(C_f, CN_f, G0_f, G_f, GN_f):
        # f and g for the solver's function evaluations, without the derivative outputs
        f_only = ca.sum2(C_f.map(N)(Zm, ca.repmat(p, 1, N), D)) + CN_f(ZNm, p)
        g_only = ca.vertcat(G0_f(Zm[:, 0], Ym[:, 0], p), ca.vec(G_f.map(M)(Zm[:, 1:], Ym[:, 1:], Pm)),
                            GN_f(ZNm, p))
        return {"x": x, "p": p, "f": f_only, "g": g_only}

    return StagewiseDerivatives(
        nlp=f_and_g(ocp.C, ocp.CN, ocp.G0, ocp.G, ocp.GN),
        nlp_compiled=f_and_g(*compiled_fg) if library is not None else None,
        grad_f=ca.Function("nlp_grad_f", [x, p], [f, grad], ["x", "p"], ["f", "grad_f_x"]),
        jac_g=ca.Function("nlp_jac_g", [x, p], [g, jac], ["x", "p"], ["g", "jac_g_x"]),
        hess_lag=ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [hess],
                             ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
        step=step_fast, tip_thrust=tip_thrust_fast, library=library,
    )


def fatrop_functions(sw: StagewiseDerivatives) -> dict[str, ca.Function]:
    """The stage-wise derivatives in the signatures of CasADi's FATROP interface (its `cache` option):
    nlp_grad_f(x, p) -> grad f; nlp_jac_g(x, p) -> (g, jac g); nlp_hess_l(x, p, lam_f, lam_g) ->
    (grad of the Lagrangian, its full symmetric Hessian)."""
    x, p = ca.MX.sym("x", sw.grad_f.size1_in(0)), ca.MX.sym("p", sw.grad_f.size1_in(1))
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", sw.hess_lag.size1_in(3))
    _, grad = sw.grad_f(x, p)
    g, jac = sw.jac_g(x, p)
    upper = sw.hess_lag(x, p, lam_f, lam_g)
    full = upper + upper.T - ca.diag(ca.diag(upper))
    return {
        "nlp_grad_f": ca.Function("nlp_grad_f", [x, p], [grad], ["x", "p"], ["grad_f_x"]),
        "nlp_jac_g": ca.Function("nlp_jac_g", [x, p], [g, jac], ["x", "p"], ["g", "jac_g_x"]),
        "nlp_hess_l": ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [lam_f * grad + ca.mtimes(jac.T, lam_g), full],
                                  ["x", "p", "lam_f", "lam_g"], ["grad_gamma_x", "hess_gamma_x_x"]),
    }


def final_multiplier_function(nlp: dict) -> ca.Function:
    """CasADi's nlp_grad (x, p, lam_f, lam_g) -> (f, g, grad_x, grad_p of the Lagrangian), which every
    CasADi NLP solver evaluates once after a solve (multipliers of the bounds and of p), from the
    differentiable SX stage functions: with it in the solver's cache the iterations can evaluate
    f and g from the compiled library, which CasADi cannot differentiate."""
    oracle = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]], ["x", "p"], ["f", "g"])
    return oracle.factory("nlp_grad", ["x", "p", "lam:f", "lam:g"], ["f", "g", "grad:gamma:x", "grad:gamma:p"],
                          {"gamma": ["f", "g"]})
