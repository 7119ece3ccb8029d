"""The solvers' derivatives of the perching NLP, assembled from the OCP's stage functions.

`stagewise_functions(ocp)` differentiates each stage function of `ocp.PerchingOcp` once (SX) and
assembles the gradient, the constraint Jacobian (block rows [.. J_z(k) J_y(k) ..]) and the exact,
block-diagonal Hessian of the Lagrangian over the N stages (MX, a map over the stages): the solver
builds in ~0.3 s instead of ~1.8 s for CasADi's flat symbolic Hessian, with identical iterates.

With a compile directory the *assembled* functions themselves (f, g, the derivatives in the
signatures of both back ends, and the 100 Hz sampler's step and tip/thrust outputs) are C-generated
into one library, compiled once and cached by codegen.py: the maps become loops over the compiled
stage functions and nothing is left for CasADi's MX virtual machine to interpret at each iteration.
CasADi cannot differentiate a compiled library, and need not: every solver gets every derivative from
here (IPOPT through its grad_f/jac_g/hess_lag options, FATROP through the function cache, see
`fatrop_functions`), and the one function CasADi's interfaces still build themselves, the final
multipliers' nlp_grad, comes from the differentiable MX NLP (`final_multiplier_function`).

FATROP's signatures: nlp_grad_f(x, p) -> grad f; nlp_jac_g(x, p) -> (g, jac g);
nlp_hess_l(x, p, lam_f, lam_g) -> (grad of the Lagrangian, its full symmetric Hessian). (JIT-compiling
CasADi's flat SX derivatives for FATROP instead took 5.6 min for N = 40 here.)
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from .codegen import compile_functions
from .model import NX
from .ocp import PerchingOcp


@dataclass(frozen=True)
class StagewiseDerivatives:
    """The NLP and its derivatives for both back ends, from the same (compiled) stage functions."""

    nlp: dict                  # {x, p, f, g} in MX over the SX stage functions: CasADi can differentiate it
    nlp_fast: dict             # the same f and g evaluated from the library (= nlp without one)
    grad_f: ca.Function        # IPOPT: (x, p) -> (f, grad f)
    jac_g: ca.Function         # both: (x, p) -> (g, jac g)
    hess_lag: ca.Function      # IPOPT: (x, p, lam_f, lam_g) -> triu(Hessian of the Lagrangian)
    fatrop_grad_f: ca.Function   # FATROP: (x, p) -> grad f
    fatrop_hess_l: ca.Function   # FATROP: (x, p, lam_f, lam_g) -> (grad of the Lagrangian, full Hessian)
    step: ca.Function          # model step, compiled when `library` is set
    tip_thrust: ca.Function    # (tip, thrust) of a state, compiled when `library` is set
    library: str | None        # the cached shared library, None: CasADi's virtual machines


def stagewise_functions(ocp: PerchingOcp, compile_dir: str | None = None) -> StagewiseDerivatives:
    """The NLP and both back ends' derivatives, assembled from `ocp`'s per-stage SX derivatives.

    Signatures as CasADi's IPOPT interface expects: grad_f(x, p) -> (f, grad_f),
    jac_g(x, p) -> (g, jac_g), hess_lag(x, p, lam_f, lam_g) -> triu(Hessian of the Lagrangian); FATROP's
    in the module doc. With compile_dir, all of them are C-generated into one library, compiled once
    (gcc -O1) and cached in compile_dir under the hash of the generated code, and loaded from there.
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
    f_only = ca.sum2(ocp.C.map(N)(Zm, ca.repmat(p, 1, N), D)) + ocp.CN(ZNm, p)
    g_only = ca.vertcat(ocp.G0(Zm[:, 0], Ym[:, 0], p), ca.vec(ocp.G.map(M)(Zm[:, 1:], Ym[:, 1:], Pm)),
                        ocp.GN(ZNm, p))
    hess_full = hess + hess.T - ca.diag(ca.diag(hess))
    funcs = [
        ca.Function("nlp_f_only", [x, p], [f_only], ["x", "p"], ["f"]),
        ca.Function("nlp_g_only", [x, p], [g_only], ["x", "p"], ["g"]),
        ca.Function("nlp_grad_f", [x, p], [f, grad], ["x", "p"], ["f", "grad_f_x"]),
        ca.Function("nlp_jac_g", [x, p], [g, jac], ["x", "p"], ["g", "jac_g_x"]),
        ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [hess], ["x", "p", "lam_f", "lam_g"],
                    ["triu_hess_gamma_x_x"]),
        ca.Function("fatrop_grad_f", [x, p], [grad], ["x", "p"], ["grad_f_x"]),
        ca.Function("fatrop_hess_l", [x, p, lam_f, lam_g], [lam_f * grad + ca.mtimes(jac.T, lam_g), hess_full],
                    ["x", "p", "lam_f", "lam_g"], ["grad_gamma_x", "hess_gamma_x_x"]),
        ocp.fun["step"], ocp.tip_thrust,
    ]
    library = None
    if compile_dir is not None:
        library = compile_functions(funcs, compile_dir)
        funcs = [ca.external(fn.name(), library) for fn in funcs]
    f_fn, g_fn, grad_f, jac_g, hess_lag, fatrop_grad_f, fatrop_hess_l, step, tip_thrust = funcs
    return StagewiseDerivatives(
        nlp={"x": x, "p": p, "f": f_only, "g": g_only},
        nlp_fast={"x": x, "p": p, "f": f_fn(x, p), "g": g_fn(x, p)},
        grad_f=grad_f, jac_g=jac_g, hess_lag=hess_lag, fatrop_grad_f=fatrop_grad_f, fatrop_hess_l=fatrop_hess_l,
        step=step, tip_thrust=tip_thrust, library=library,
    )


def fatrop_functions(sw: StagewiseDerivatives) -> dict[str, ca.Function]:
    """The derivatives under the names CasADi's FATROP interface looks them up by (its `cache` option,
    which wants the function's own name to be the key: hence one-call wrappers)."""
    def renamed(fn: ca.Function, name: str) -> ca.Function:
        if fn.name() == name:
            return fn
        args = [ca.MX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
        out = fn(*args)
        return ca.Function(name, args, list(out) if isinstance(out, (list, tuple)) else [out],
                           fn.name_in(), fn.name_out())

    return {"nlp_grad_f": renamed(sw.fatrop_grad_f, "nlp_grad_f"), "nlp_jac_g": renamed(sw.jac_g, "nlp_jac_g"),
            "nlp_hess_l": renamed(sw.fatrop_hess_l, "nlp_hess_l")}


def final_multiplier_function(nlp: dict) -> ca.Function:
    """CasADi's nlp_grad (x, p, lam_f, lam_g) -> (f, g, grad_x, grad_p of the Lagrangian), which every
    CasADi NLP solver evaluates once after a solve (multipliers of the bounds and of p), from the
    differentiable SX stage functions: with it in the solver's cache the iterations can evaluate
    f and g from the compiled library, which CasADi cannot differentiate."""
    oracle = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]], ["x", "p"], ["f", "g"])
    return oracle.factory("nlp_grad", ["x", "p", "lam:f", "lam:g"], ["f", "g", "grad:gamma:x", "grad:gamma:p"],
                          {"gamma": ["f", "g"]})
