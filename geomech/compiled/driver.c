
#include <math.h>
#include <stdlib.h>
#include <string.h>

#define GM_EXPORT __attribute__((visibility("default")))
/* the helpers below serve some libraries only (implicit kernels, Anderson, the Jacobian) */
#define GM_HELPER static __attribute__((unused))
#define N2 @N2@
/* inputs per step (the forced equations' u, held over a step and carried after the state in the
   kernels' argument z = (state, u)); 0 for Hamilton's equations */
#define NU @NU@

/* The reference's test; for the chord a stall counts as round-off only if some iteration
   contracted the residual by CHORD_STALL or more (drop: the smallest ratio so far). */
/* |r|_inf / max(1, |z|_inf), the reference's relative residual; a NaN anywhere gives NaN (a
   loop of comparisons, not libm's fmax, which drops NaNs and is a call per entry). */
GM_HELPER double gm_norm(const double* r, long nr, const double* z) {
  double m = 0, s = 1, a;
  long j;
  for (j = 0; j < nr; j++) { a = fabs(r[j]); if (!(a <= m)) m = a; }
  for (j = 0; j < N2; j++) { a = fabs(z[j]); if (!(a <= s)) s = a; }
  return m / s;
}

/* Anderson acceleration of depth 2 of the chord iteration g(w) = w - M^-1 r(w): from the last
   three iterates x0, x1, x2 (oldest first) and their chord steps f_j = g(x_j) - x_j, the iterate
   x2 + f2 - sum_j gamma_j (dx_j + df_j), gamma the least-squares solution of
   [df_0 df_1] gamma = f2 (df_0 = f1 - f0, df_1 = f2 - f1, likewise dx). Written into out;
   returns 0 (out untouched) where the 2x2 normal equations are ill-conditioned. */
GM_HELPER int gm_anderson(long n, const double* x0, const double* x1, const double* x2, const double* f0,
                       const double* f1, const double* f2, double* out) {
  double a11 = 0, a12 = 0, a22 = 0, b1 = 0, b2 = 0, d1, d2, det, g1, g2;
  long j;
  for (j = 0; j < n; j++) {
    d1 = f1[j] - f0[j]; d2 = f2[j] - f1[j];
    a11 += d1 * d1; a12 += d1 * d2; a22 += d2 * d2; b1 += d1 * f2[j]; b2 += d2 * f2[j];
  }
  det = a11 * a22 - a12 * a12;
  if (!(det > 1e-10 * a11 * a22)) return 0;
  g1 = (a22 * b1 - a12 * b2) / det;
  g2 = (a11 * b2 - a12 * b1) / det;
  for (j = 0; j < n; j++)
    out[j] = x2[j] + f2[j] - g1 * (x1[j] - x0[j] + f1[j] - f0[j]) - g2 * (x2[j] - x1[j] + f2[j] - f1[j]);
  return 1;
}

GM_HELPER int gm_converged(double rn, double rp, double drop, double tol, double floor_, int chord) {
  if (rn <= tol) return 1;
  if (rn <= floor_ && rn > 0.5 * rp) return chord ? (drop <= @STALL@) : 1;
  return 0;
}

typedef int (*gm_fn)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);

/* the driver's work space, freed at each return */
#define GM_FREE do { free(wrk); free(buf); free(metric);@FREES@ } while (0)

/* det(G) / trace(G)^k of the symmetric k x k matrix G (column-major): a lower bound of
   1 / cond(G) for a positive semi-definite G. By a Cholesky factorisation into T (k x k work
   space), the product of the squared pivots each over the trace (no overflow); 0 where a pivot
   is not positive (G not positive definite, or not finite), 1 for k = 0. */
GM_HELPER double gm_condition_bound(const double* G, long k, double* T) {
  double trace = 0, bound = 1, s, a;
  long i, j, p;
  if (k == 0) return 1;
  for (i = 0; i < k; i++) trace += G[i + i * k];
  memcpy(T, G, sizeof(double) * k * k);
  for (j = 0; j < k; j++) {
    s = T[j + j * k];
    for (p = 0; p < j; p++) s -= T[j + p * k] * T[j + p * k];
    if (!(s > 0) || !(trace > 0)) return 0;
    bound *= s / trace;
    s = sqrt(s);
    T[j + j * k] = s;
    for (i = j + 1; i < k; i++) {
      a = T[i + j * k];
      for (p = 0; p < j; p++) a -= T[i + p * k] * T[j + p * k];
      T[i + j * k] = a / s;
    }
  }
  return bound;
}

/* jac <- M jac (N2 x N2, column-major), skipping the zeros of jac; T is work space. */
GM_HELPER void gm_left_multiply(const double* M, double* jac, double* T) {
  long i, j, k;
  double f;
  for (j = 0; j < N2; j++) {
    for (i = 0; i < N2; i++) T[i + j * N2] = 0;
    for (k = 0; k < N2; k++) {
      f = jac[k + j * N2];
      if (f == 0) continue;
      for (i = 0; i < N2; i++) T[i + j * N2] += M[i + k * N2] * f;
    }
  }
  memcpy(jac, T, sizeof(double) * N2 * N2);
}

/* jac <- (E - C A^-1 B) jac: the step Jacobian of an implicit kernel by the implicit function
   theorem, from A = dr/dw (nw, nw), B = dr/dz0 (nw, N2), C = dz1/dw (N2, nw), E = dz1/dz0
   (N2, N2), all column-major; A and B are overwritten (Gaussian elimination with partial
   pivoting), T (N2, N2) is work space. Returns 0 if A is singular. */
GM_HELPER int gm_chain(long nw, double* A, double* B, const double* C, double* E, double* jac, double* T,
                    double* piv) {
  long i, j, k, p;
  double s, a, f;
  char used[N2];  /* the columns of B (of z0) that the residual depends on: the others stay 0 */
  for (j = 0; j < N2; j++) {
    used[j] = 0;
    for (i = 0; i < nw; i++) if (B[i + j * nw] != 0) { used[j] = 1; break; }
  }
  for (k = 0; k < nw; k++) {
    p = k; a = fabs(A[k + k * nw]);
    for (i = k + 1; i < nw; i++) if (fabs(A[i + k * nw]) > a) { a = fabs(A[i + k * nw]); p = i; }
    if (!(a > 0)) return 0;
    piv[k] = (double) p;
    if (p != k) {
      for (j = 0; j < nw; j++) { s = A[k + j * nw]; A[k + j * nw] = A[p + j * nw]; A[p + j * nw] = s; }
      for (j = 0; j < N2; j++) if (used[j]) { s = B[k + j * nw]; B[k + j * nw] = B[p + j * nw]; B[p + j * nw] = s; }
    }
    for (i = k + 1; i < nw; i++) {
      f = A[i + k * nw] / A[k + k * nw];
      A[i + k * nw] = f;  /* the multiplier: A holds L (unit diagonal) and U, for gm_lu_solve */
      if (f == 0) continue;
      for (j = k + 1; j < nw; j++) A[i + j * nw] -= f * A[k + j * nw];
      for (j = 0; j < N2; j++) if (used[j]) B[i + j * nw] -= f * B[k + j * nw];
    }
  }
  for (j = 0; j < N2; j++) {
    if (!used[j]) continue;
    for (k = nw - 1; k >= 0; k--) {
      s = B[k + j * nw];
      for (i = k + 1; i < nw; i++) s -= A[k + i * nw] * B[i + j * nw];
      B[k + j * nw] = s / A[k + k * nw];
    }
  }
  /* T = E - C X, skipping the zeros of C and of X's unused columns */
  memcpy(T, E, sizeof(double) * N2 * N2);
  for (j = 0; j < N2; j++) {
    if (!used[j]) continue;
    for (k = 0; k < nw; k++) {
      f = B[k + j * nw];
      if (f == 0) continue;
      for (i = 0; i < N2; i++) T[i + j * N2] -= C[i + k * N2] * f;
    }
  }
  gm_left_multiply(T, jac, E);
  return 1;
}

/* x <- A^-1 x from gm_chain's factors of A (row interchanges piv, multipliers below the diagonal,
   U on and above it). */
GM_HELPER void gm_lu_solve(long n, const double* LU, const double* piv, double* x) {
  long i, k, p;
  double s;
  for (k = 0; k < n; k++) {
    p = (long) piv[k];
    if (p != k) { s = x[k]; x[k] = x[p]; x[p] = s; }
  }
  for (i = 1; i < n; i++) {
    s = x[i];
    for (k = 0; k < i; k++) s -= LU[i + k * n] * x[k];
    x[i] = s;
  }
  for (i = n - 1; i >= 0; i--) {
    s = x[i];
    for (k = i + 1; k < n; k++) s -= LU[i + k * n] * x[k];
    x[i] = s / LU[i + i * n];
  }
}

/* out <- w - A^-1 r, from gm_chain's factors of A: a Newton step with a factored Jacobian. */
GM_HELPER void gm_lu_step(long n, const double* LU, const double* piv, const double* w, const double* r,
                       double* out) {
  long j;
  for (j = 0; j < n; j++) out[j] = r[j];
  gm_lu_solve(n, LU, piv, out);
  for (j = 0; j < n; j++) out[j] = w[j] - out[j];
}

/* Run n steps from Z[0] (row-major (n+1, N2)) with step sizes hs (n,) and, where NU > 0, the
   inputs U (row-major (n, NU)) held over each step (else U is not used). Writes Z[1..], the
   iterations of each step (its), det(G_D) / trace(G_D)^k at each new state (gd), and
   info[0] = 1 if the last step stopped by non-convergence (or, with the Jacobian, at a
   singular dr/dw). In a library built with the Jacobian, jac (N2, N2, column-major) is
   multiplied from the left by each converged step's dz1/dz0 (else it is not used).
   Returns the number of steps done; a return value < n stops at the first step that did not
   converge or whose state is not finite (that state is written, and jac holds the product of
   the steps done). */
GM_EXPORT long @ENTRY@(const double* hs, long n, double tol, double floor_, long max_iter,
                        double* Z, long* its, double* info, double* gd, double* jac, const double* U) {
  casadi_int iw[@IW@ + 1];
  double *wrk = (double*) malloc(sizeof(double) * (@W@ + 1));
  /* G_D at a state and the work space of its condition bound */
  double *metric = (double*) malloc(sizeof(double) * (2 * @KD@ * @KD@ + 1));
  double *buf = (double*) malloc(sizeof(double) * (9 * @NW@ + @NJ@ + 2 * (N2 + NU) + 4
                                                   + (@JAC@ ? (@NW@ + N2) * (@NW@ + N2) + 2 * N2 * N2 : 0)));
  /* hist: the last three chord iterates and steps of a kernel, for gm_anderson */
  double *hist = buf, *w = hist + 6 * @NW@, *w2 = w + @NW@, *r = w2 + @NW@, *jn = r + @NW@;
  double *za = jn + @NJ@, *zb = za + N2 + NU;
  /* the sensitivities dr/dw, dr/dz0, dz1/dw, dz1/dz0 and a product (column-major), for jac */
  double *sA = zb + N2 + NU, *sB = sA + @NW@ * @NW@, *sC = sB + @NW@ * N2, *sE = sC + N2 * @NW@, *sT = sE + N2 * N2;
  const casadi_real* arg[@ARG@ + 1];
  casadi_real* res[@RES@ + 1];
  long i, j;
@DECLARATIONS@
  (void) tol; (void) floor_; (void) max_iter; (void) U;  /* an explicit method iterates nothing */
  info[0] = 0;
  for (i = 0; i < n; i++) {
    long total = 0;
    int ok = 1;
    double *zout = Z + (i + 1) * N2;
    memcpy(za, Z + i * N2, sizeof(double) * N2);
    if (NU) memcpy(za + N2, U + i * NU, sizeof(double) * NU);
    if (@JAC@) memcpy(sT + N2 * N2, jac, sizeof(double) * N2 * N2);  /* restored if the step fails */
@KERNELS@
    memcpy(zout, za, sizeof(double) * N2);
    its[i] = total;
    arg[0] = zout; res[0] = metric;
    basis_g(arg, res, iw, wrk, 0);
    gd[i] = gm_condition_bound(metric, @KD@, metric + @KD@ * @KD@);
    if (!ok) { info[0] = 1; GM_FREE; return i; }
    for (j = 0; j < N2; j++) if (!isfinite(zout[j])) {
      if (@JAC@) memcpy(jac, sT + N2 * N2, sizeof(double) * N2 * N2);
      GM_FREE; return i;
    }
  }
  GM_FREE;
  return n;
}
