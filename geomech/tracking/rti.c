/* One real-time iteration of geomech's MPC: the horizon's QP, linearised on the forced step of a
 * discretization map, solved by HPIPM (the structure-exploiting Riccati interior-point solver
 * that casadi ships). geomech/tracking/compiled.py writes, before this file, the sizes
 * (GM_NQ: q, GM_NK: y, GM_NM: u, GM_NX: a tangent state, GM_NW: the step's Newton unknowns,
 * GM_NG: bounded state quantities, GM_NE: the tracking error) and the prototypes of casadi's generated functions (casadi's
 * calling convention; dense outputs, column-major):
 *
 *   gm_newton (W, x, u, h)      -> r (NW), dr/dW (NW x NW)              the forced step's equations
 *   gm_guess  (x, u, h)         -> W (NW)                               their predictor
 *   gm_sens   (W, x, u, h, xn)  -> Phi (NX), dPhi/dW (NX x NW), dPhi/dp (NX x NP),
 *                                  dr/dp (NW x NP), x1 (NXQ)            p = (d, du), NP = NX + NM
 *   gm_track  (x, xref)         -> e (NE), de/dd (NE x NX), eps (NX), deps/dd (NX x NX)
 *                                                                       the tracking errors
 *   gm_bounds (x)               -> g (NG), dg/dd (NG x NX)              the bounded quantities
 *   gm_retract(x, d)            -> x (+) d (NXQ)
 *   gm_velocity(q, v)           -> y = Pi(q) v (NK)                     a measured velocity in D
 *
 * with x = (q, y) a state (NXQ = NQ + NK numbers), d a tangent vector at x (chart coordinates of
 * q, then y), x1 the end of the step from x under the held input u, Phi = x1 (-) xn its
 * coordinates at xn. The implicit function theorem gives dW/dp = -(dr/dW)^-1 dr/dp, so the
 * step's Jacobians are [A B] = dPhi/dp - dPhi/dW (dr/dW)^-1 dr/dp and its defect b = Phi: the
 * linearised step is d_k+1 = A d_k + B du_k + b. Stage k < N of the QP in (d_k, du_k):
 *
 *   1/2 (e + E d)^T Q (e + E d) + 1/2 (u + du - uref)^T R (u + du - uref),       Q (NE x NE)
 *   lo_u <= u + du <= hi_u,    lo_g - s <= g + G d <= hi_g + s,   s >= 0 (k >= 1)
 *
 * with the slacks s costed z^T s + 1/2 s^T Z s (an exact penalty for z above the multipliers);
 * stage N costs 1/2 (eps + Eps d)^T P (eps + Eps d) (P: NX x NX, the cost-to-go); and d_0 = 0: the plan starts at the measured state.
 * Newton's stopping rule is geomech's (geomech.integrators.base.converged, without the chord):
 * |r| <= tol, or |r| <= floor and |r| > |r_previous| / 2, with |r| the inf-norm relative to
 * max(1, |x|_inf).
 */

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "hpipm_d_ocp_qp.h"
#include "hpipm_d_ocp_qp_dim.h"
#include "hpipm_d_ocp_qp_ipm.h"
#include "hpipm_d_ocp_qp_sol.h"

#define GM_EXPORT __attribute__((visibility("default")))
#define GM_NXQ (GM_NQ + GM_NK)
#define GM_NP (GM_NX + GM_NM)
#define GM_NG1 (GM_NG + 1) /* array sizes that stay valid for NG = 0, NW = 0 */
#define GM_NW1 (GM_NW + 1)

/* the settings of gm_mpc_create, in this order */
enum { S_TOL, S_FLOOR, S_NEWTON_MAX, S_QP_TOL, S_SOFT_LINEAR, S_SOFT_QUADRATIC, S_QP_MODE, S_WARM_START, S_WARM_MIN,
       S_HOT_ITERATIONS, S_COUNT };
/* what gm_mpc_iterate writes in info, in this order */
enum { I_QP_STATUS, I_QP_ITERATIONS, I_NEWTON_ITERATIONS, I_NEWTON_MAX, I_DEFECT, I_RES_STAT, I_RES_EQ,
       I_RES_INEQ, I_RES_COMP, I_SLACK, I_STAGE, I_COLD_RESTARTS, I_COUNT };
/* gm_mpc_iterate's return value besides HPIPM's status (0 solved, 1 iteration limit, 2 step too
 * small, 3 NaN, 4 inconsistent equalities) */
#define GM_NEWTON_FAILED (-1)

typedef int (*gm_fn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int);

typedef struct {
    long N;
    double settings[S_COUNT];
    double Q[GM_NE * GM_NE], R[GM_NM * GM_NM];
    double ulo[GM_NM], uhi[GM_NM], glo[GM_NG1], ghi[GM_NG1];
    int idxbu[GM_NM], nbu;
    int solved; /* whether the solver's solution is the last QP's (for the warm start) */
    struct d_ocp_qp_dim dim;
    struct d_ocp_qp qp;
    struct d_ocp_qp_sol sol;
    struct d_ocp_qp_ipm_arg arg;
    struct d_ocp_qp_ipm_ws ws;
    void *dim_mem, *qp_mem, *ws_mem;
    casadi_int *iw; /* casadi's work arrays, for the largest function */
    casadi_real *w;
} gm_mpc;

/* LU with partial pivoting of the n x n column-major A, in place; 0 if it is singular */
static int gm_lu(int n, double *A, int *piv) {
    for (int j = 0; j < n; ++j) {
        int p = j;
        for (int i = j + 1; i < n; ++i)
            if (fabs(A[i + j * n]) > fabs(A[p + j * n])) p = i;
        piv[j] = p;
        if (!(fabs(A[p + j * n]) > 0.0) || !isfinite(A[p + j * n])) return 0;
        if (p != j)
            for (int c = 0; c < n; ++c) {
                double t = A[j + c * n];
                A[j + c * n] = A[p + c * n];
                A[p + c * n] = t;
            }
        for (int i = j + 1; i < n; ++i) {
            double l = A[i + j * n] /= A[j + j * n];
            for (int c = j + 1; c < n; ++c) A[i + c * n] -= l * A[j + c * n];
        }
    }
    return 1;
}

/* X := LU^-1 X for the n x nrhs column-major X */
static void gm_lu_solve(int n, const double *LU, const int *piv, double *X, int nrhs) {
    for (int c = 0; c < nrhs; ++c) {
        double *b = X + c * n;
        for (int j = 0; j < n; ++j) {
            double t = b[piv[j]];
            b[piv[j]] = b[j];
            b[j] = t;
            for (int i = j + 1; i < n; ++i) b[i] -= LU[i + j * n] * b[j];
        }
        for (int j = n - 1; j >= 0; --j) {
            b[j] /= LU[j + j * n];
            for (int i = 0; i < j; ++i) b[i] -= LU[i + j * n] * b[j];
        }
    }
}

static double gm_inf_norm(int n, const double *x) {
    double m = 0.0;
    for (int i = 0; i < n; ++i) {
        double a = fabs(x[i]);
        if (!(a <= m)) m = a; /* a NaN stays */
    }
    return m;
}

/* C = A^T W A and c = A^T W e for the column-major A (rows x cols) and W (rows x rows) */
static void gm_weigh(int rows, int cols, const double *A, const double *W, const double *e, double *C, double *c) {
    double WA[GM_NE * GM_NX > GM_NX * GM_NX ? GM_NE * GM_NX : GM_NX * GM_NX], We[GM_NE > GM_NX ? GM_NE : GM_NX];
    for (int i = 0; i < rows; ++i) {
        double t = 0.0;
        for (int l = 0; l < rows; ++l) t += W[i + l * rows] * e[l];
        We[i] = t;
    }
    for (int j = 0; j < cols; ++j)
        for (int i = 0; i < rows; ++i) {
            double t = 0.0;
            for (int l = 0; l < rows; ++l) t += W[i + l * rows] * A[l + j * rows];
            WA[i + j * rows] = t;
        }
    for (int j = 0; j < cols; ++j) {
        double t = 0.0;
        for (int l = 0; l < rows; ++l) t += A[l + j * rows] * We[l];
        c[j] = t;
        for (int i = 0; i < cols; ++i) {
            double v = 0.0;
            for (int l = 0; l < rows; ++l) v += A[l + i * rows] * WA[l + j * rows];
            C[i + j * cols] = v;
        }
    }
}

static void gm_work_size(casadi_int *iw, casadi_int *w) {
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    *iw = 0;
    *w = 0;
#define GM_WORK(f)                                    \
    f##_work(&sz_arg, &sz_res, &sz_iw, &sz_w);        \
    if (sz_iw > *iw) *iw = sz_iw;                     \
    if (sz_w > *w) *w = sz_w;
    GM_WORK(gm_newton) GM_WORK(gm_guess) GM_WORK(gm_sens) GM_WORK(gm_track) GM_WORK(gm_bounds)
    GM_WORK(gm_retract) GM_WORK(gm_velocity)
#undef GM_WORK
}

GM_EXPORT void gm_mpc_free(void *mem) {
    gm_mpc *s = mem;
    if (!s) return;
    free(s->dim_mem);
    free(s->qp_mem);
    free(s->ws_mem);
    free(s->iw);
    free(s->w);
    free(s);
}

/* The solver for a horizon of N steps: Q (NE x NE) and R (NM x NM) column-major, the input bounds
 * ulo, uhi (NM; +-inf where there is none), the state bounds glo, ghi (NG), settings (S_COUNT).
 * NULL if memory runs out. */
GM_EXPORT void *gm_mpc_create(long N, const double *Q, const double *R, const double *ulo, const double *uhi,
                              const double *glo, const double *ghi, const double *settings) {
    gm_mpc *s = calloc(1, sizeof(gm_mpc));
    int *sizes = calloc(6 * (N + 1), sizeof(int));
    if (!s || !sizes) {
        free(s);
        free(sizes);
        return NULL;
    }
    s->N = N;
    memcpy(s->settings, settings, sizeof(s->settings));
    memcpy(s->Q, Q, sizeof(s->Q));
    memcpy(s->R, R, sizeof(s->R));
    for (int i = 0; i < GM_NM; ++i)
        if (isfinite(ulo[i]) || isfinite(uhi[i])) {
            s->idxbu[s->nbu] = i;
            s->ulo[s->nbu] = isfinite(ulo[i]) ? ulo[i] : -1e30;
            s->uhi[s->nbu] = isfinite(uhi[i]) ? uhi[i] : 1e30;
            s->nbu++;
        }
    for (int i = 0; i < GM_NG; ++i) {
        s->glo[i] = glo[i];
        s->ghi[i] = ghi[i];
    }
    int *nx = sizes, *nu = nx + N + 1, *nbx = nu + N + 1, *nbu = nbx + N + 1, *ng = nbu + N + 1, *ns = ng + N + 1;
    for (long k = 0; k <= N; ++k) {
        nx[k] = GM_NX;
        nu[k] = k < N ? GM_NM : 0;
        nbx[k] = k == 0 ? GM_NX : 0;
        nbu[k] = k < N ? s->nbu : 0;
        ng[k] = k > 0 ? GM_NG : 0;
        ns[k] = k > 0 ? GM_NG : 0;
    }
    s->dim_mem = malloc(d_ocp_qp_dim_memsize(N));
    if (s->dim_mem) {
        d_ocp_qp_dim_create(N, &s->dim, s->dim_mem);
        d_ocp_qp_dim_set_all(nx, nu, nbx, nbu, ng, ns, &s->dim);
        d_ocp_qp_dim_set_nbxe(0, GM_NX, &s->dim); /* d_0 = 0: an equality, not a box of width 0 */
    }
    free(sizes);
    if (!s->dim_mem) {
        gm_mpc_free(s);
        return NULL;
    }
    hpipm_size_t qp_size = d_ocp_qp_memsize(&s->dim), sol_size = d_ocp_qp_sol_memsize(&s->dim),
                 arg_size = d_ocp_qp_ipm_arg_memsize(&s->dim);
    s->qp_mem = malloc(qp_size + sol_size + arg_size);
    if (!s->qp_mem) {
        gm_mpc_free(s);
        return NULL;
    }
    d_ocp_qp_create(&s->dim, &s->qp, s->qp_mem);
    d_ocp_qp_sol_create(&s->dim, &s->sol, (char *)s->qp_mem + qp_size);
    d_ocp_qp_ipm_arg_create(&s->dim, &s->arg, (char *)s->qp_mem + qp_size + sol_size);
    d_ocp_qp_ipm_arg_set_default((enum hpipm_mode)(int)settings[S_QP_MODE], &s->arg);
    double tol = settings[S_QP_TOL], warm_min = settings[S_WARM_MIN];
    d_ocp_qp_ipm_arg_set_lam0_min(&warm_min, &s->arg);
    d_ocp_qp_ipm_arg_set_t0_min(&warm_min, &s->arg);
    d_ocp_qp_ipm_arg_set_tol_stat(&tol, &s->arg);
    d_ocp_qp_ipm_arg_set_tol_eq(&tol, &s->arg);
    d_ocp_qp_ipm_arg_set_tol_ineq(&tol, &s->arg);
    d_ocp_qp_ipm_arg_set_tol_comp(&tol, &s->arg);
    s->ws_mem = malloc(d_ocp_qp_ipm_ws_memsize(&s->dim, &s->arg));
    casadi_int iw, w;
    gm_work_size(&iw, &w);
    s->iw = malloc((iw + 1) * sizeof(casadi_int));
    s->w = malloc((w + 1) * sizeof(casadi_real));
    if (!s->ws_mem || !s->iw || !s->w) {
        gm_mpc_free(s);
        return NULL;
    }
    d_ocp_qp_ipm_ws_create(&s->dim, &s->arg, &s->ws, s->ws_mem);
    /* the constant parts of the QP: which inputs are bounded, d_0's bound, the slacks */
    int idxbx[GM_NX], idxs[GM_NG1];
    double Z[GM_NG1], z[GM_NG1], zero[GM_NX + GM_NG1];
    for (int i = 0; i < GM_NX; ++i) idxbx[i] = i;
    memset(zero, 0, sizeof(zero));
    d_ocp_qp_set_idxbx(0, idxbx, &s->qp);
    d_ocp_qp_set_idxbxe(0, idxbx, &s->qp);
    d_ocp_qp_set_lbx(0, zero, &s->qp);
    d_ocp_qp_set_ubx(0, zero, &s->qp);
    for (int i = 0; i < GM_NG; ++i) {
        Z[i] = settings[S_SOFT_QUADRATIC];
        z[i] = settings[S_SOFT_LINEAR];
    }
    for (long k = 0; k <= N; ++k) {
        if (k < N && s->nbu) d_ocp_qp_set_idxbu(k, s->idxbu, &s->qp);
        if (k > 0 && GM_NG) {
            for (int i = 0; i < GM_NG; ++i) idxs[i] = (k < N ? s->nbu : 0) + i; /* in [bounds; g] of stage k */
            d_ocp_qp_set_idxs(k, idxs, &s->qp);
            d_ocp_qp_set_Zl(k, Z, &s->qp);
            d_ocp_qp_set_Zu(k, Z, &s->qp);
            d_ocp_qp_set_zl(k, z, &s->qp);
            d_ocp_qp_set_zu(k, z, &s->qp);
            d_ocp_qp_set_lls(k, zero, &s->qp);
            d_ocp_qp_set_lus(k, zero, &s->qp);
        }
    }
    return s;
}

/* y = Pi(q) v: the measured velocity v (nv) as its nearest motion in D, in the basis */
GM_EXPORT int gm_mpc_measure(void *mem, const double *q, const double *v, double *y) {
    gm_mpc *s = mem;
    const casadi_real *arg[8] = {q, v};
    casadi_real *res[8] = {y};
    return gm_velocity(arg, res, s->iw, s->w, 0);
}

/* Newton on the step equations of stage x, u from W (the predictor where W is not finite); J is
 * left holding the LU factors of dr/dW at the root. Returns the iterations, or -1. */
static int gm_newton_solve(gm_mpc *s, const double *x, const double *u, double h, double *W, double *J, int *piv) {
    double r[GM_NW1];
    if (GM_NW == 0) return 0; /* an explicit step */
    const casadi_real *arg[8];
    casadi_real *res[8];
    if (!isfinite(W[0])) {
        arg[0] = x, arg[1] = u, arg[2] = &h, res[0] = W;
        if (gm_guess(arg, res, s->iw, s->w, 0)) return -1;
    }
    double scale = fmax(1.0, gm_inf_norm(GM_NXQ, x)), previous = INFINITY;
    int max_iter = (int)s->settings[S_NEWTON_MAX];
    for (int it = 0;; ++it) {
        arg[0] = W, arg[1] = x, arg[2] = u, arg[3] = &h, res[0] = r, res[1] = J;
        if (gm_newton(arg, res, s->iw, s->w, 0)) return -1;
        double rn = gm_inf_norm(GM_NW, r) / scale;
        if (!isfinite(rn)) return -1;
        int done = rn <= s->settings[S_TOL] || (rn <= s->settings[S_FLOOR] && rn > 0.5 * previous);
        if (!gm_lu(GM_NW, J, piv)) return -1;
        if (done) return it;
        if (it == max_iter) return -1;
        gm_lu_solve(GM_NW, J, piv, r, 1);
        for (int i = 0; i < GM_NW; ++i) W[i] -= r[i];
        previous = rn;
    }
}

/* One real-time iteration (see the top of the file) on the plan X ((N+1) x NXQ, X[0] the measured
 * state), U (N x NM), the Newton unknowns W (N x NW, warm starts; NaN: the predictor), the
 * reference Xref ((N+1) x NXQ), Uref (N x NM), the terminal weight P (NX x NX), the step h and the
 * QP's iteration budget. extend: first set X[N] to the step from X[N-1] under U[N-1] (the plan
 * shifted by one step). On success (0) the plan is moved by the QP's solution; otherwise X and U
 * are left as they came (X[N] extended). info (I_COUNT): see the enum. */
GM_EXPORT long gm_mpc_iterate(void *mem, double *X, double *U, double *W, const double *Xref, const double *Uref,
                              const double *P, double h, long extend, long qp_iter_max, double *info) {
    gm_mpc *s = mem;
    long N = s->N;
    double J[GM_NW1 * GM_NW1], Phi[GM_NX], PW[GM_NX * GM_NW1], Pp[GM_NX * GM_NP], rp[GM_NW1 * GM_NP], x1[GM_NXQ];
    double AB[GM_NX * GM_NP], e[GM_NE], E[GM_NE * GM_NX], eps[GM_NX], Eps[GM_NX * GM_NX], Qk[GM_NX * GM_NX],
        qk[GM_NX], rk[GM_NM], S[GM_NM * GM_NX];
    double g[GM_NG1], G[GM_NG1 * GM_NX], D[GM_NG1 * GM_NM + 1], lo[GM_NG1 + GM_NM], hi[GM_NG1 + GM_NM];
    int piv[GM_NW1];
    const casadi_real *arg[8];
    casadi_real *res[8];
    int warm = s->solved && (int)s->settings[S_WARM_START];
    s->solved = 0; /* until this QP is solved */
    memset(S, 0, sizeof(S));
    memset(D, 0, sizeof(D));
    for (int i = 0; i < I_COUNT; ++i) info[i] = 0.0;
    for (long k = 0; k <= N; ++k) {
        double *x = X + k * GM_NXQ;
        if (k < N) {
            const double *u = U + k * GM_NM;
            double *Wk = W + k * GM_NW;
            int its = gm_newton_solve(s, x, u, h, Wk, J, piv);
            if (its < 0) {
                info[I_STAGE] = (double)k;
                return GM_NEWTON_FAILED;
            }
            info[I_NEWTON_ITERATIONS] += its;
            if (its > info[I_NEWTON_MAX]) info[I_NEWTON_MAX] = its;
            double *xn = X + (k + 1) * GM_NXQ;
            arg[0] = Wk, arg[1] = x, arg[2] = u, arg[3] = &h, arg[4] = xn;
            res[0] = Phi, res[1] = PW, res[2] = Pp, res[3] = rp, res[4] = x1;
            if (gm_sens(arg, res, s->iw, s->w, 0)) return GM_NEWTON_FAILED;
            if (extend && k == N - 1) { /* the plan's new last state: its defect vanishes */
                memcpy(xn, x1, sizeof(x1));
                if (gm_sens(arg, res, s->iw, s->w, 0)) return GM_NEWTON_FAILED;
            }
            gm_lu_solve(GM_NW, J, piv, rp, GM_NP);
            for (int j = 0; j < GM_NP; ++j)
                for (int i = 0; i < GM_NX; ++i) {
                    double t = Pp[i + j * GM_NX];
                    for (int l = 0; l < GM_NW; ++l) t -= PW[i + l * GM_NX] * rp[l + j * GM_NW];
                    AB[i + j * GM_NX] = t;
                }
            double defect = gm_inf_norm(GM_NX, Phi);
            if (!(defect <= info[I_DEFECT])) info[I_DEFECT] = defect;
            d_ocp_qp_set_A(k, AB, &s->qp);
            d_ocp_qp_set_B(k, AB + GM_NX * GM_NX, &s->qp);
            d_ocp_qp_set_b(k, Phi, &s->qp);
            const double *ur = Uref + k * GM_NM;
            for (int i = 0; i < GM_NM; ++i) {
                double t = 0.0;
                for (int l = 0; l < GM_NM; ++l) t += s->R[i + l * GM_NM] * (u[l] - ur[l]);
                rk[i] = t;
            }
            d_ocp_qp_set_R(k, s->R, &s->qp);
            d_ocp_qp_set_S(k, S, &s->qp);
            d_ocp_qp_set_r(k, rk, &s->qp);
            if (s->nbu) {
                for (int i = 0; i < s->nbu; ++i) {
                    lo[i] = s->ulo[i] - u[s->idxbu[i]];
                    hi[i] = s->uhi[i] - u[s->idxbu[i]];
                }
                d_ocp_qp_set_lbu(k, lo, &s->qp);
                d_ocp_qp_set_ubu(k, hi, &s->qp);
            }
        }
        arg[0] = x, arg[1] = Xref + k * GM_NXQ, res[0] = e, res[1] = E, res[2] = eps, res[3] = Eps;
        if (gm_track(arg, res, s->iw, s->w, 0)) return GM_NEWTON_FAILED;
        if (k < N)
            gm_weigh(GM_NE, GM_NX, E, s->Q, e, Qk, qk);
        else
            gm_weigh(GM_NX, GM_NX, Eps, P, eps, Qk, qk);
        d_ocp_qp_set_Q(k, Qk, &s->qp);
        d_ocp_qp_set_q(k, qk, &s->qp);
        if (k > 0 && GM_NG) {
            arg[0] = x, res[0] = g, res[1] = G;
            if (gm_bounds(arg, res, s->iw, s->w, 0)) return GM_NEWTON_FAILED;
            for (int i = 0; i < GM_NG; ++i) {
                lo[i] = s->glo[i] - g[i];
                hi[i] = s->ghi[i] - g[i];
            }
            d_ocp_qp_set_C(k, G, &s->qp);
            if (k < N) d_ocp_qp_set_D(k, D, &s->qp);
            d_ocp_qp_set_lg(k, lo, &s->qp);
            d_ocp_qp_set_ug(k, hi, &s->qp);
        }
    }
    /* the QP: hot-started from the last QP (HPIPM's warm_start = 3) within S_HOT_ITERATIONS
     * iterations, else (or when there is none) from HPIPM's own initial point with the rest of
     * the budget; a hot start stalls now and then where the active set changes. (Moving the last
     * solution's multipliers and slacks one stage earlier first, to match the shifted plan,
     * changed nothing measurable: 2.24 iterations a call with it and without, on the perturbed
     * cart of tests/test_mpc.py; 7.2 from HPIPM's own start.) */
    int status = 1, iterations = 0, used = 0;
    if (warm) {
        int mode = 3, iter_max = (int)fmin((double)qp_iter_max, s->settings[S_HOT_ITERATIONS]);
        d_ocp_qp_ipm_arg_set_warm_start(&mode, &s->arg);
        d_ocp_qp_ipm_arg_set_iter_max(&iter_max, &s->arg);
        d_ocp_qp_ipm_solve(&s->qp, &s->sol, &s->arg, &s->ws);
        d_ocp_qp_ipm_get_status(&s->ws, &status);
        d_ocp_qp_ipm_get_iter(&s->ws, &used);
    }
    if (status != 0 && used < qp_iter_max) {
        int mode = 0, iter_max = (int)qp_iter_max - used;
        if (warm) info[I_COLD_RESTARTS] = 1.0;
        d_ocp_qp_ipm_arg_set_warm_start(&mode, &s->arg);
        d_ocp_qp_ipm_arg_set_iter_max(&iter_max, &s->arg);
        d_ocp_qp_ipm_solve(&s->qp, &s->sol, &s->arg, &s->ws);
        d_ocp_qp_ipm_get_status(&s->ws, &status);
        d_ocp_qp_ipm_get_iter(&s->ws, &iterations);
    }
    iterations += used;
    info[I_QP_STATUS] = status;
    info[I_QP_ITERATIONS] = iterations;
    d_ocp_qp_ipm_get_max_res_stat(&s->ws, info + I_RES_STAT);
    d_ocp_qp_ipm_get_max_res_eq(&s->ws, info + I_RES_EQ);
    d_ocp_qp_ipm_get_max_res_ineq(&s->ws, info + I_RES_INEQ);
    d_ocp_qp_ipm_get_max_res_comp(&s->ws, info + I_RES_COMP);
    if (status != 0) return status;
    s->solved = 1;
    double d[GM_NX], du[GM_NM], moved[GM_NXQ], sl[GM_NG1];
    for (long k = 0; k <= N; ++k) {
        if (k > 0) {
            d_ocp_qp_sol_get_x(k, &s->sol, d);
            arg[0] = X + k * GM_NXQ, arg[1] = d, res[0] = moved;
            if (gm_retract(arg, res, s->iw, s->w, 0)) return GM_NEWTON_FAILED;
            memcpy(X + k * GM_NXQ, moved, sizeof(moved));
            if (GM_NG) {
                d_ocp_qp_sol_get_sl(k, &s->sol, sl);
                for (int i = 0; i < GM_NG; ++i) if (sl[i] > info[I_SLACK]) info[I_SLACK] = sl[i];
                d_ocp_qp_sol_get_su(k, &s->sol, sl);
                for (int i = 0; i < GM_NG; ++i) if (sl[i] > info[I_SLACK]) info[I_SLACK] = sl[i];
            }
        }
        if (k < N) {
            d_ocp_qp_sol_get_u(k, &s->sol, du);
            for (int i = 0; i < GM_NM; ++i) U[k * GM_NM + i] += du[i];
        }
    }
    return 0;
}
