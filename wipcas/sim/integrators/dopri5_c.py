"""The C of the dopri5 driver (appended to the CasADi-generated rhs and diag; see
:mod:`wipcas.sim.integrators.dopri5`).

The text is a template: ``@RHS@`` and ``@DIAG@`` are the generated functions' names,
``@RHS4@`` and ``@DIAG4@`` their lane-wise twins' (:mod:`wipcas.sim.integrators.lanes_c`,
whose C goes in at ``@LANES@``), and ``@NX@``, ``@ND@`` the closed loop's state and
diagnostic sizes; everything else (P, the segments, the grid, the tolerances) is an
argument, so one library serves every scenario of a structure.  A run is written as a lane
(``wip_lane_advance``, which returns whenever it needs the right-hand side), so that a
single run and a batch thread of four runs share one copy of the algorithm.  The embedded
pair is printed in from its tableau (:func:`tableau_source`: ``@TABLEAU@``, ``@STAGES@`` and
the error and dense-output sums; :mod:`~wipcas.sim.integrators.tableaus`).  The error norm,
the step-size controller and the initial step follow SciPy's ``RK45``
(``scipy/integrate/_ivp/rk.py`` and ``common.py``: SAFETY 0.9, MIN_FACTOR 0.2, MAX_FACTOR 10,
exponent -1/(error order + 1), RMS norm with scale atol + max(|y|, |y_new|) rtol).
"""
import re

from wipcas.sim.integrators.tableaus import DP5, Tableau

#: C put in front of the whole library (:func:`preamble`): ``WIP_CLONES``, the attribute that
#: compiles a function twice, and ``WIP_FMIN``/``WIP_FMAX`` (CasADi's fmin and fmax)
PREAMBLE = r"""
/* ---- wipcas dopri5 library preamble (wipcas.sim.integrators.dopri5_c) ---- */
#include <math.h>
/* The run and CasADi's functions are compiled twice on x86-64 with glibc, for AVX2 and for
   the baseline, and the loader picks one (an ifunc): the AVX2 clone does the state loops
   four doubles at a time, and CasADi's scalar code in the three-operand VEX form (fewer
   register copies).  No FMA (-ffp-contract=off, and "avx2" does not enable it): each clone
   does the same IEEE operations in the same order, so both give the same numbers bit for
   bit */
#if !defined(WIP_NO_CLONES) && defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__) \
    && defined(__GLIBC__) && defined(__has_attribute)
#if __has_attribute(target_clones)
#define WIP_CLONES __attribute__((target_clones("avx2", "default")))
#endif
#endif
#ifndef WIP_CLONES
#define WIP_CLONES
#endif
/* CasADi's fmin and fmax: glibc's on x86-64 written out (minsd/maxsd; a NaN operand gives
   the other one), so the compiler inlines them instead of calling libm; as the lane-wise
   twins' (tested against the machine's libm at -0, +0, NaN, inf, ...); elsewhere libm's */
#if defined(__x86_64__) && defined(__GLIBC__)
#define WIP_FMIN(a, b) ((a) < (b) || (b) != (b) ? (a) : (b))
#define WIP_FMAX(a, b) ((a) > (b) || (b) != (b) ? (a) : (b))
#else
#define WIP_FMIN(a, b) fmin(a, b)
#define WIP_FMAX(a, b) fmax(a, b)
#endif
/* Vector libm (WIP_VMATH: the library links glibc's libmvec, -lmvec).  The functions that
   call sin, cos, exp or tanh (CasADi's rhs and diag, their lane-wise twins) are compiled in
   two copies instead of as clones (:func:`vector_copies`): the baseline copy calls libm, the
   AVX2 copy glibc's vector functions of four doubles (_ZGVdN4v_*; max 4 ulp from the true
   value, glibc's manual), for one value as well (in every lane, lane 0 kept).  libmvec gives
   each lane a function of that lane's value alone (tested: any four values together give
   each one's own result), so a run of four lanes and a single run get the same bits.  Both
   copies are picked by the test the loader uses for the clones (AVX2), so every function
   of the library uses the same libm on a machine. */
#if defined(WIP_VMATH) && !defined(WIP_NO_CLONES) && defined(__x86_64__) && defined(__GNUC__) \
    && !defined(__clang__) && defined(__GLIBC__) && defined(__GLIBC_PREREQ)
#if __GLIBC_PREREQ(2, 22)
#define WIP_VX 1
#endif
#endif
#ifdef WIP_VX
#pragma GCC diagnostic ignored "-Wpsabi"   /* the vectors are passed in AVX2 code only */
#define WIP_VX_TARGET __attribute__((target("avx2")))
#define WIP_VX_INLINE static inline __attribute__((always_inline)) WIP_VX_TARGET
typedef double wip_vx4 __attribute__((vector_size(32)));
wip_vx4 _ZGVdN4v_sin(wip_vx4);
wip_vx4 _ZGVdN4v_cos(wip_vx4);
wip_vx4 _ZGVdN4v_exp(wip_vx4);
WIP_VX_INLINE wip_vx4 wip_vx_sin4(wip_vx4 v) { return _ZGVdN4v_sin(v); }
WIP_VX_INLINE wip_vx4 wip_vx_cos4(wip_vx4 v) { return _ZGVdN4v_cos(v); }
WIP_VX_INLINE wip_vx4 wip_vx_exp4(wip_vx4 v) { return _ZGVdN4v_exp(v); }
#if __GLIBC_PREREQ(2, 35)
wip_vx4 _ZGVdN4v_tanh(wip_vx4);
WIP_VX_INLINE wip_vx4 wip_vx_tanh4(wip_vx4 v) { return _ZGVdN4v_tanh(v); }
#else   /* libmvec's tanh came with glibc 2.35: libm's, lane by lane */
WIP_VX_INLINE wip_vx4 wip_vx_tanh4(wip_vx4 v) {
  wip_vx4 r = {tanh(v[0]), tanh(v[1]), tanh(v[2]), tanh(v[3])}; return r;
}
#endif
#define WIP_VX_SCALAR(f) WIP_VX_INLINE double wip_vx_##f(double x) { \
  wip_vx4 v = {x, x, x, x}; return wip_vx_##f##4(v)[0]; }
WIP_VX_SCALAR(sin)
WIP_VX_SCALAR(cos)
WIP_VX_SCALAR(exp)
WIP_VX_SCALAR(tanh)
/* 1: this machine runs the AVX2 copies (the loader's test for the AVX2 clones) */
static int wip_vx_on;
__attribute__((constructor)) static void wip_vx_init(void) {
  __builtin_cpu_init();
  wip_vx_on = __builtin_cpu_supports("avx2") ? 1 : 0;
}
#endif
/* ---- end of the preamble ---- */
"""


def preamble(clones: bool = True, vmath: bool = False) -> str:
    """:data:`PREAMBLE`, put before CasADi's C of the library so that its functions and the
    driver share the macros; ``clones=False``: no AVX2 clone anywhere (tests); ``vmath``:
    the AVX2 copies call glibc's libmvec (the library must link ``-lmvec``)."""
    return (("#define WIP_NO_CLONES 1\n" if not clones else "")
            + ("#define WIP_VMATH 1\n" if vmath else "") + PREAMBLE)


#: the definition line of a function of the library: attributes, return type, name, parameters
_DEFINITION = re.compile(r"^(?:WIP_CLONES )?static (?:WIP_CLONES )?(int|void) (\w+)\(([^)]*)\) \{$",
                         re.M)
#: a call of a libm function the AVX2 copies take from libmvec: in CasADi's C (``sin(``) and
#: in a lane-wise twin (``wip_v4_sin(``, ``wip_v4_sincos(``)
_VX_CALL = re.compile(r"\b(wip_v4_)?(sin|cos|exp|tanh|sincos)\(")


def vector_copies(source: str, names, vx_bodies: dict | None = None) -> str:
    """``source`` with each function named in ``names`` defined three times: ``NAME_base``
    as it is (libm; without clone attributes), ``NAME_vx`` for AVX2 with its sin, cos, exp
    and tanh from libmvec (``wip_vx_*`` for a scalar, ``wip_v4x_*`` in a twin), and ``NAME``,
    which calls the one this machine runs (``wip_vx_on``).  Only under ``WIP_VX``: without
    it (no libmvec, no clones, another compiler) every ``NAME`` is the function as it was.
    ``vx_bodies``: {NAME: the AVX2 copy's body, ``{`` to ``}``} instead of the substitution
    (:func:`~wipcas.sim.integrators.lanes_c.grouped_source`: the calls four values at a time)."""
    names, vx_bodies = set(names), vx_bodies or {}
    out, pos = [], 0
    for m in _DEFINITION.finditer(source):
        ret, name, params = m.groups()
        if name not in names:
            continue
        end = source.index("\n}\n", m.end()) + 3
        body = source[m.end():end]
        args = ", ".join(re.findall(r"(\w+)\s*$", p)[0] for p in params.split(","))
        vx_body = (vx_bodies[name][1:] if name in vx_bodies else
                   _VX_CALL.sub(lambda c: ("wip_v4x_" if c.group(1) else "wip_vx_") + c.group(2)
                                + "(", body))
        call = f"wip_vx_on ? {name}_vx({args}) : {name}_base({args})"
        out += [source[pos:m.start()], "#ifdef WIP_VX\n",
                f"static {ret} {name}_base({params}) {{{body}",
                f"static WIP_VX_TARGET {ret} {name}_vx({params}) {{{vx_body}",
                f"static {ret} {name}({params}) {{\n  "
                + (f"return {call};" if ret != "void" else f"if (wip_vx_on) {name}_vx({args}); "
                   f"else {name}_base({args});") + "\n}\n#else\n", source[m.start():end],
                "#endif\n"]
        pos = end
        names.discard(name)
    if names:   # a copy with libm beside another with libmvec would split single and batch
        raise RuntimeError(f"vector_copies: no definition of {sorted(names)} in the C text")
    return "".join(out) + source[pos:]


#: C of ``wip_on_threads(worker, pool, n)``: ``worker(pool)`` on ``n`` pthreads, joined (the
#: calling thread alone for one, when none can be made, or when none starts); the batch of
#: the dopri5 and the rk library (``@THREADS@`` in their templates)
THREADS = r"""
static void wip_on_threads(void *(*worker)(void *), void *pool, int n_threads) {
  if (n_threads <= 1) { worker(pool); return; }
  pthread_t *th = malloc((size_t) n_threads * sizeof(pthread_t));
  if (!th) { worker(pool); return; }
  int started = 0;
  for (int i = 0; i < n_threads; i++)
    if (pthread_create(&th[i], NULL, worker, pool) == 0) started++; else break;
  if (started == 0) worker(pool);
  for (int i = 0; i < started; i++) pthread_join(th[i], NULL);
  free(th);
}
"""

#: bump when the C changes (it is part of the library's content hash anyway)
SOURCE = r"""
/* ---- wipcas dopri5 driver (wipcas.sim.integrators.dopri5_c) ---- */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <pthread.h>
#include <stdint.h>
#if defined(__linux__)
#include <sys/mman.h>
#include <unistd.h>
#ifndef MADV_POPULATE_WRITE
#define MADV_POPULATE_WRITE 23    /* Linux 5.14 */
#endif
/* fault a batch run's new output block in with one call: its pages would otherwise fault
   one by one as the rows are written (a 1000-run batch: 160,000 faults, 0.3 s of kernel time,
   about half of it saved).  Only page tables change, never a value; an older kernel answers
   EINVAL, which is ignored (the writes then fault the pages in as before). */
static long wip_page_size(void) { return sysconf(_SC_PAGESIZE); }
static void wip_populate(const double *p, size_t n, long page) {
  if (page <= 0) return;
  uintptr_t a = (uintptr_t) p & ~((uintptr_t) page - 1), e = (uintptr_t) (p + n);
  (void) madvise((void *) a, e - a, MADV_POPULATE_WRITE);
}
#else
static long wip_page_size(void) { return 0; }
static void wip_populate(const double *p, size_t n, long page) { (void) p; (void) n; (void) page; }
#endif

#define WIP_NX @NX@
#define WIP_ND @ND@
#define WIP_EXPORT __attribute__((visibility("default")))
/* the state loops, inlined into each clone of the run (so the AVX2 one vectorises them) */
#define WIP_INLINE static inline __attribute__((always_inline))

enum { ST_COMPLETED = 0, ST_FELL = 1, ST_DIVERGED = 2, ST_FAILED = 3, ST_BUDGET = 4 };
enum { FAIL_NONE = 0, FAIL_MIN_STEP = 1, FAIL_MAX_STEPS = 2 };
/* info[] entries */
enum { I_STOP, I_K, I_TFALL, I_NSTEP, I_NRHS, I_NREJ, I_FAIL, I_TFAIL, I_MAXTH, I_PEAKL,
       I_PEAKR, I_NONFIN, I_LASTBAD, I_LASTOK, I_XE, I_YE, I_PHIE, I_THETA, I_THPREV, I_NSAT, I_N };

@TABLEAU@
typedef struct {
  const double *P;
  const double *X0;          /* WIP_NX */
  int n_out;                 /* grid rows 0..n_out */
  const double *tgrid;       /* n_out + 1 */
  int n_seg;
  const double *seg_end;     /* n_seg: segment j is [seg_end[j-1], seg_end[j]] (seg_end[-1] = 0) */
  const double *seg_noise;   /* (n_seg + 1) x 7: the held noise of segment j; row n_seg: at t_end */
  const double *seg_kick;    /* n_seg: theta_dot jump at the end of segment j */
  double rtol, atol, max_wall_s, fall_angle, div_limit;
  long long max_steps;       /* per output interval */
  double *Xout;              /* 7 columns of n_out + 1 rows (column i at Xout + i ld), or NULL */
  double *Dout;              /* WIP_ND columns of n_out + 1 rows (column j at Dout + j ld), or NULL */
  long long ld;              /* distance between two columns of Xout and of Dout (>= n_out + 1) */
  const int *mcol;           /* D columns x_e, y_e, phi_e, tau_l, tau_r (for the metrics) */
  double pos_tol, ang_tol;
  double torque_limit;       /* N m: rows with max(|tau_l|, |tau_r|) >= it are counted (I_NSAT) */
  double *info;              /* I_N */
} wip_run_t;

/* the scratch of the scalar CasADi calls (one per thread) */
typedef struct {
  casadi_int *iw; casadi_real *w; const casadi_real **arg; casadi_real **res;
} wip_work_t;

static double wip_now(void) {
  struct timespec ts; clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double) ts.tv_sec + 1e-9 * (double) ts.tv_nsec;
}

static int wip_work_init(wip_work_t *wk) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w, a2, r2, i2, w2;
  @RHS@_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  @DIAG@_work(&a2, &r2, &i2, &w2);
  if (a2 > sz_arg) sz_arg = a2;
  if (r2 > sz_res) sz_res = r2;
  if (i2 > sz_iw) sz_iw = i2;
  if (w2 > sz_w) sz_w = w2;
  wk->arg = malloc((size_t) (sz_arg + 1) * sizeof(*wk->arg));
  wk->res = malloc((size_t) (sz_res + 1) * sizeof(*wk->res));
  wk->iw = malloc((size_t) (sz_iw + 1) * sizeof(*wk->iw));
  wk->w = malloc((size_t) (sz_w + 1) * sizeof(*wk->w));
  return (wk->arg && wk->res && wk->iw && wk->w) ? 0 : -1;
}

static void wip_work_free(wip_work_t *wk) {
  free(wk->arg); free(wk->res); free(wk->iw); free(wk->w);
}

static void wip_rhs(wip_work_t *wk, double t, const double *X, const double *P, const double *n,
                    double *Xdot) {
  wk->arg[0] = &t; wk->arg[1] = X; wk->arg[2] = P; wk->arg[3] = n;
  wk->res[0] = Xdot;
  @RHS@(wk->arg, wk->res, wk->iw, wk->w, 0);
}

#ifdef WIP_SCALAR_DIAG
static void wip_diag(wip_work_t *wk, double t, const double *X, const double *P, const double *n,
                     double *D) {
  wk->arg[0] = &t; wk->arg[1] = X; wk->arg[2] = P; wk->arg[3] = n;
  wk->res[0] = D;
  @DIAG@(wk->arg, wk->res, wk->iw, wk->w, 0);
}
#endif

/* the RMS norm of v / scale; the squares summed in four partial sums (interleaved, then
   paired), so the sum is not one chain of 107 dependent additions (as numpy's norm, which
   SciPy's RK45 uses, leaves the order to BLAS ddot's partial sums) */
WIP_INLINE double wip_rms(const double *v, const double *scale) {
  double s[4] = {0.0, 0.0, 0.0, 0.0};
  int i = 0;
  for (; i + 4 <= WIP_NX; i += 4)
    for (int l = 0; l < 4; l++) { double q = v[i + l] / scale[i + l]; s[l] += q * q; }
  for (; i < WIP_NX; i++) { double q = v[i] / scale[i]; s[0] += q * q; }
  return sqrt(((s[0] + s[1]) + (s[2] + s[3])) / WIP_NX);
}

/* Q = K^T PD: the coefficients of the step's dense output, stored by power (Q[j][i] for
   x^(j+1) of state i) so that both loops below run over contiguous states (vectorised);
   each sum is accumulated over the stages q = 0..WIP_NK-1 in order */
WIP_INLINE void wip_dense_coeffs(double *const *K, double Q[][WIP_NX]) {
  for (int j = 0; j < WIP_NPOW; j++) {
    @DENSE_P@
    double *restrict q = Q[j];
    for (int i = 0; i < WIP_NX; i++) {
      double s = 0.0;
      @DENSE_SUM@
      q[i] = s;
    }
  }
}

WIP_INLINE void wip_dense(double x, double h, const double *restrict y_old, const double Q[][WIP_NX],
                      double *restrict y) {
  @DENSE_POWERS@
  for (int i = 0; i < WIP_NX; i++)
    y[i] = y_old[i] + h * (@DENSE_POLY@);
}

@LANES@
/* the running metrics of grid row k (states' theta and finiteness, its diagnostics: column j
   at D[s j]) */
#define D(j) D[(size_t) s * (size_t) (j)]
static void wip_row_metrics(wip_run_t *r, int k, double theta, int finite, const double *D, int s) {
  for (int i = 0; i < WIP_ND; i++) if (!isfinite(D(i))) finite = 0;
  double *info = r->info;
  if (!finite && info[I_NONFIN] < 0) info[I_NONFIN] = k;
  /* maxima over the finite values (-1: none yet) */
  if (isfinite(theta) && fabs(theta) > info[I_MAXTH]) info[I_MAXTH] = fabs(theta);
  double tl = D(r->mcol[3]), tr = D(r->mcol[4]);
  if (isfinite(tl) && fabs(tl) > info[I_PEAKL]) info[I_PEAKL] = fabs(tl);
  if (isfinite(tr) && fabs(tr) > info[I_PEAKR]) info[I_PEAKR] = fabs(tr);
  /* a saturated row: max(|tau_l|, |tau_r|) >= limit, NaN propagating (as numpy.maximum) */
  double al = fabs(tl), ar = fabs(tr);
  if (isfinite(r->torque_limit) && !isnan(al) && !isnan(ar) && (al > ar ? al : ar) >= r->torque_limit)
    info[I_NSAT] += 1.0;
  /* the last row's values (the final errors of the metrics) */
  info[I_XE] = D(r->mcol[0]); info[I_YE] = D(r->mcol[1]); info[I_PHIE] = D(r->mcol[2]);
  info[I_THPREV] = k > 0 ? info[I_THETA] : theta; info[I_THETA] = theta;
  int ok = fabs(D(r->mcol[0])) < r->pos_tol && fabs(D(r->mcol[1])) < r->pos_tol
        && fabs(D(r->mcol[2])) < r->ang_tol && fabs(theta) < r->ang_tol;
  if (!ok) info[I_LASTBAD] = k;
  info[I_LASTOK] = ok;
}
#undef D

/* Grid rows wait here in fours, lane-major (element j of row l at [4 j + l]), for their
   diagnostics at four points in one call (@DIAG4@: the same operations lane by lane as
   @DIAG@, so the same numbers).  The metrics take the rows in order when they are flushed;
   nothing in the integration reads them, so waiting changes no number.  The rows waiting
   are consecutive (k[l] = k[0] + l): each diagnostic's m values are one store into Dout. */
typedef struct {
  int m, k[4], xfin[4];
  double t[4], X[WIP_NX * 4], n[7 * 4], D[(WIP_ND > 0 ? WIP_ND : 1) * 4];
} wip_rows_t;

static void wip_flush(wip_run_t *r, wip_work_t *wk, wip_rows_t *q) {
  const int m = q->m;
  if (m == 0) return;
  for (int l = m; l < 4; l++) {          /* unused lanes: a copy of row 0 (finite inputs) */
    q->t[l] = q->t[0];
    for (int i = 0; i < WIP_NX; i++) q->X[4 * i + l] = q->X[4 * i];
    for (int i = 0; i < 7; i++) q->n[4 * i + l] = q->n[4 * i];
  }
#ifdef WIP_SCALAR_DIAG
  for (int l = 0; l < 4; l++) {          /* @DIAG@ row by row (no lane-wise twin) */
    double X[WIP_NX], n[7], D[WIP_ND > 0 ? WIP_ND : 1];
    for (int i = 0; i < WIP_NX; i++) X[i] = q->X[4 * i + l];
    for (int i = 0; i < 7; i++) n[i] = q->n[4 * i + l];
    wip_diag(wk, q->t[l], X, r->P, n, D);
    for (int j = 0; j < WIP_ND; j++) q->D[4 * j + l] = D[j];
  }
#else
  (void) wk;
  const double *arg[4] = {q->t, q->X, r->P, q->n};
  double *res[1] = {q->D};
  @DIAG4@(arg, res);
#endif
  const size_t ld = (size_t) r->ld;
  if (r->Dout && m == 4)                 /* (a fixed size: one move, not a memcpy call) */
    for (int j = 0; j < WIP_ND; j++)
      memcpy(r->Dout + (size_t) j * ld + q->k[0], q->D + 4 * j, 4 * sizeof(double));
  else if (r->Dout)
    for (int j = 0; j < WIP_ND; j++)
      memcpy(r->Dout + (size_t) j * ld + q->k[0], q->D + 4 * j, (size_t) m * sizeof(double));
  for (int l = 0; l < m; l++) wip_row_metrics(r, q->k[l], q->X[4 * 3 + l], q->xfin[l], q->D + l, 4);
  q->m = 0;
}

/* one grid row: its states now, its diagnostics and metrics when four rows wait */
static void wip_emit(wip_run_t *r, wip_work_t *wk, wip_rows_t *q, int k, const double *X,
                     const double *n) {
  const size_t ld = (size_t) r->ld;
  if (r->Xout) for (int i = 0; i < 7; i++) r->Xout[(size_t) i * ld + k] = X[i];
  int finite = 1;
  for (int i = 0; i < 7; i++) if (!isfinite(X[i])) finite = 0;
  if (q->m > 0 && k != q->k[q->m - 1] + 1) wip_flush(r, wk, q);   /* (never: rows go one by one) */
  const int l = q->m;
  q->k[l] = k; q->t[l] = r->tgrid[k]; q->xfin[l] = finite;
  for (int i = 0; i < WIP_NX; i++) q->X[4 * i + l] = X[i];
  for (int i = 0; i < 7; i++) q->n[4 * i + l] = n[i];
  if (++q->m == 4) wip_flush(r, wk, q);
}

/* the x in (0, 1] where |theta| first reaches the fall angle on the dense output
   (|theta(0)| < fall <= |theta(1)|): bisection on the polynomial */
static double wip_fall_x(double h, const double *y_old, const double Q[][WIP_NX], double fall) {
  double lo = 0.0, hi = 1.0;
  for (int it = 0; it < 60; it++) {
    double x = 0.5 * (lo + hi), x2 = x * x;
    double th = y_old[3] + h * (@FALL_POLY@);
    if (fabs(th) >= fall) hi = x; else lo = x;
  }
  return hi;
}

/* ---- one run as a lane ----
   A run is a lane: wip_lane_advance() goes on from where the lane stopped until it needs
   the right-hand side at (rq_t, rq_y, n) into rq_out, and returns 1 (or 0 when the run has
   ended).  Whoever drives the lane evaluates that and calls it again: a single run calls
   @RHS@ (@SYM@_run); a batch thread evaluates the requests of four lanes -- four runs --
   in one call of @RHS@'s lane-wise twin (@SYM@_batch).  Both give the same numbers, so a
   run does exactly the same operations in the same order whoever drives it. */
enum { PC_START, PC_INIT1, PC_INIT2, PC_LOOP, @PC_STAGES@, PC_DONE };

typedef struct {
  wip_run_t *r;
  int pc, stop, k_next, seg, fell_pending, rejected;
  long long nstep, nrej, steps_here, nrhs;
  double t, t_deadline, h_abs, h, t_new, min_step, h0, d1;
  const double *n;                               /* the held noise of the segment */
  double rq_t; const double *rq_y; double *rq_out;  /* the right-hand side it waits for */
  /* the state before and after the step, and the stages K[0..6] (K[0]: f at the state):
     pointers into ybuf and Kbuf, swapped (not copied) when a step is accepted */
  double *y, *y_new, *K[WIP_NK];
  double ybuf[2][WIP_NX], Kbuf[WIP_NK][WIP_NX], ytmp[WIP_NX], scale[WIP_NX], err[WIP_NX];
  double Q[WIP_NPOW][WIP_NX];
  wip_rows_t rows;
} wip_lane_t;

/* the grid rows at the lane's t, from its state y (after a breakpoint's kick and noise
   switch, if t is one); a row with |theta| at the fall angle ends the run: the lane's stop */
static int wip_rows_at_t(wip_lane_t *L, wip_work_t *wk) {
  wip_run_t *r = L->r;
  while (L->k_next <= r->n_out && r->tgrid[L->k_next] <= L->t) {
    wip_emit(r, wk, &L->rows, L->k_next, L->y, L->n);
    L->steps_here = 0;
    if (fabs(L->y[3]) >= r->fall_angle) { L->stop = ST_FELL; break; }
    L->k_next++;
  }
  return L->stop;
}

#define WIP_REQUEST(pc_, t_, y_, out_) \
  do { L->pc = (pc_); L->rq_t = (t_); L->rq_y = (y_); L->rq_out = (out_); return 1; } while (0)

static WIP_CLONES int wip_lane_advance(wip_lane_t *L, wip_work_t *wk) {
  wip_run_t *r = L->r;
  double *info = r->info;
  const double SAFETY = 0.9, MIN_FACTOR = 0.2, MAX_FACTOR = 10.0, EXPO = WIP_EXPO;
  const double rtol = r->rtol, atol = r->atol, fall = r->fall_angle;
  double *y = L->y, *y_new = L->y_new, *restrict ytmp = L->ytmp;
  double *restrict scale = L->scale, *restrict err = L->err;
  double *const *K = L->K, *f = K[0];
  int i;
  switch (L->pc) {
    case PC_START: break;
    case PC_INIT1: goto init1;
    case PC_INIT2: goto init2;
    case PC_LOOP: goto loop;
@PC_CASES@    default: return 0;
  }
  L->t = 0.0; L->t_deadline = wip_now() + r->max_wall_s;
  L->stop = ST_COMPLETED; L->k_next = 1; L->seg = 0; L->fell_pending = 0;
  L->nstep = L->nrej = L->steps_here = L->nrhs = 0;
  L->rows.m = 0;
  L->y = y = L->ybuf[0]; L->y_new = y_new = L->ybuf[1];
  for (i = 0; i < WIP_NK; i++) L->K[i] = L->Kbuf[i];
  f = K[0];
  memcpy(y, r->X0, sizeof L->ybuf[0]);
  L->n = r->seg_noise;
  wip_emit(r, wk, &L->rows, 0, y, L->n);
  WIP_REQUEST(PC_INIT1, L->t, y, f);
init1:
  /* initial step (SciPy select_initial_step with the pair's error order, over [0, t_end]) */
  {
    for (i = 0; i < WIP_NX; i++) scale[i] = atol + fabs(y[i]) * rtol;
    double d0 = wip_rms(y, scale), d1 = wip_rms(f, scale), h0;
    h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
    if (h0 > r->tgrid[r->n_out]) h0 = r->tgrid[r->n_out];
    for (i = 0; i < WIP_NX; i++) ytmp[i] = y[i] + h0 * f[i];
    L->h0 = h0; L->d1 = d1;
    WIP_REQUEST(PC_INIT2, L->t + h0, ytmp, K[1]);
  }
init2:
  {
    const double h0 = L->h0, d1 = L->d1;
    for (i = 0; i < WIP_NX; i++) err[i] = K[1][i] - f[i];
    double d2 = wip_rms(err, scale) / h0, h1;
    double dm = d1 > d2 ? d1 : d2;
    h1 = (d1 <= 1e-15 && d2 <= 1e-15) ? fmax(1e-6, h0 * 1e-3) : pow(0.01 / dm, WIP_H1_EXPO);
    L->h_abs = fmin(fmin(100 * h0, h1), r->tgrid[r->n_out]);
  }
loop:
  while (L->seg < r->n_seg) {
    if (L->t >= r->seg_end[L->seg]) {          /* landed on the segment's end */
      y[6] += r->seg_kick[L->seg];
      L->seg++;
      L->n = r->seg_noise + 7 * (size_t) L->seg;
      if (wip_rows_at_t(L, wk) != ST_COMPLETED) goto done;
      if (L->seg < r->n_seg) WIP_REQUEST(PC_LOOP, L->t, y, f);   /* the rhs jumps here: no FSAL */
      continue;
    }
    if ((L->nstep & 31) == 0 && wip_now() > L->t_deadline) { L->stop = ST_BUDGET; goto done; }
    if (L->steps_here >= r->max_steps) { L->stop = ST_FAILED; info[I_FAIL] = FAIL_MAX_STEPS; goto done; }
    L->min_step = 10.0 * fabs(nextafter(L->t, INFINITY) - L->t);
    if (L->h_abs < L->min_step) L->h_abs = L->min_step;
    L->rejected = 0;
attempt:
    if (L->h_abs < L->min_step) {
      L->stop = ST_FAILED; info[I_FAIL] = FAIL_MIN_STEP; info[I_TFAIL] = L->t; goto done;
    }
    {
      const double t_bound = r->seg_end[L->seg];
      double h = L->h_abs, t_new = L->t + h;
      if (t_new > t_bound) { t_new = t_bound; }
      h = t_new - L->t; L->h_abs = fabs(h);
      L->h = h; L->t_new = t_new;
    }
@STAGES@
    {
      const double h = L->h, t = L->t, t_new = L->t_new;
      int bad = 0;
      for (i = 0; i < 7; i++) if (!(fabs(y_new[i]) <= r->div_limit)) bad = 1;
      for (i = 7; i < WIP_NX; i++) if (!isfinite(y_new[i])) bad = 1;
      if (bad) {
        /* a trial state not finite or above the limit is an infinite error: rejected with the
           smallest factor, as SciPy's RK45 rejects an error norm of inf (a step grown over a
           run at rest, error 0, can overshoot so); only when no smaller step is left is the
           run diverged, at t */
        if (L->h_abs * MIN_FACTOR < L->min_step) { L->stop = ST_DIVERGED; info[I_TFAIL] = t; goto done; }
        L->h_abs *= MIN_FACTOR;
        L->rejected = 1;
        L->nrej++;
        goto attempt;
      }
      for (i = 0; i < WIP_NX; i++) {
        /* fmax(|y|, |y_new|) as a comparison (vectorised): y_new is finite here (checked
           above), and for a non-NaN second argument both give the same number */
        double ay = fabs(y[i]), an = fabs(y_new[i]);
        scale[i] = atol + (ay > an ? ay : an) * rtol;
        err[i] = h * (@ERR_SUM@);
      }
      const double err_norm = wip_rms(err, scale);
      if (err_norm < 1.0) {
        double factor = err_norm == 0.0 ? MAX_FACTOR
                        : fmin(MAX_FACTOR, SAFETY * pow(err_norm, EXPO));
        if (L->rejected && factor > 1.0) factor = 1.0;
        L->h_abs *= factor;
      } else {
        L->h_abs *= fmax(MIN_FACTOR, SAFETY * pow(err_norm, EXPO));
        L->rejected = 1;
        L->nrej++;
        goto attempt;
      }
      L->nstep++; L->steps_here++;
      /* the dense output's coefficients, made only when this step needs them: a grid row
         strictly inside (t, t_new) or a fall crossing (a step that ends on a breakpoint with
         no row inside -- every step of a run with noise held on the grid -- skips them) */
      int have_q = 0;
      const int crosses = !L->fell_pending && fabs(y[3]) < fall && fabs(y_new[3]) >= fall;
      if ((L->k_next <= r->n_out && r->tgrid[L->k_next] < t_new) || crosses) {
        wip_dense_coeffs(K, L->Q);
        have_q = 1;
      }
      if (crosses) {
        info[I_TFALL] = t + wip_fall_x(h, y, (const double (*)[WIP_NX]) L->Q, fall) * h;
        L->fell_pending = 1;
      } else if (L->fell_pending && fabs(y_new[3]) < fall) {
        L->fell_pending = 0;             /* back inside before any grid row saw it */
      }
      /* grid rows strictly inside (t, t_new): dense output; a row at t_new waits for the
         segment end's kick and noise switch, if t_new is one */
      while (have_q && L->k_next <= r->n_out && r->tgrid[L->k_next] < t_new) {
        double x = (r->tgrid[L->k_next] - t) / h;
        wip_dense(x, h, y, (const double (*)[WIP_NX]) L->Q, ytmp);
        wip_emit(r, wk, &L->rows, L->k_next, ytmp, L->n);
        L->steps_here = 0;
        if (fabs(ytmp[3]) >= fall) { L->stop = ST_FELL; break; }
        L->k_next++;
      }
      if (L->stop != ST_COMPLETED) goto done;
      /* y <- y_new, f <- K[WIP_NK - 1] (FSAL): swapped */
      L->y = y_new; L->y_new = y; y = L->y; y_new = L->y_new;
      double *k0 = L->K[0]; L->K[0] = L->K[WIP_NK - 1]; L->K[WIP_NK - 1] = k0; f = K[0];
      L->t = t_new;
    }
    if (L->t < r->seg_end[L->seg] && wip_rows_at_t(L, wk) != ST_COMPLETED) goto done;
  }
done:
  wip_flush(r, wk, &L->rows);            /* the rows still waiting for diagnostics */
  if (L->stop == ST_FELL) {
    info[I_K] = L->k_next;
    if (!L->fell_pending || !isfinite(info[I_TFALL])) {   /* a grid row saw it first: interpolate */
      info[I_TFALL] = NAN;
    }
  } else if (L->stop == ST_DIVERGED) {
    info[I_K] = L->k_next;              /* rows 0..k_next-1 are kept */
    info[I_TFAIL] = L->t;
  } else if (L->stop == ST_COMPLETED) {
    info[I_K] = r->n_out;
  } else {
    info[I_K] = L->k_next - 1;          /* the last row written */
  }
  info[I_STOP] = L->stop; info[I_NSTEP] = (double) L->nstep; info[I_NRHS] = (double) L->nrhs;
  info[I_NREJ] = (double) L->nrej;
  L->pc = PC_DONE;
  return 0;
}

static void wip_info_init(wip_run_t *r) {
  double *info = r->info;
  for (int i = 0; i < I_N; i++) info[i] = 0.0;
  info[I_NONFIN] = -1; info[I_LASTBAD] = -1; info[I_TFALL] = NAN;
  info[I_MAXTH] = -1; info[I_PEAKL] = -1; info[I_PEAKR] = -1;
}

/* a lane on run r, up to its first request (0: none, the run has ended) */
static int wip_lane_start(wip_lane_t *L, wip_run_t *r, wip_work_t *wk) {
  wip_info_init(r);
  L->r = r; L->pc = PC_START;
  return wip_lane_advance(L, wk);
}

/* one run, the right-hand side by @RHS@ */
static int wip_run_scalar(wip_run_t *r, wip_work_t *wk, wip_lane_t *L) {
  int more = wip_lane_start(L, r, wk);
  while (more) {
    wip_rhs(wk, L->rq_t, L->rq_y, r->P, L->n, L->rq_out);
    L->nrhs++;
    more = wip_lane_advance(L, wk);
  }
  return L->stop;
}

WIP_EXPORT int @SYM@_run(wip_run_t *r) {
  wip_work_t wk = {0, 0, 0, 0};
  wip_lane_t *L = malloc(sizeof *L);
  wip_info_init(r);
  if (!L || wip_work_init(&wk) != 0) {
    free(L); wip_work_free(&wk);
    r->info[I_STOP] = -1;                /* no memory: the caller raises MemoryError */
    return -1;
  }
  int stop = wip_run_scalar(r, &wk, L);
  free(L); wip_work_free(&wk);
  return stop;
}

/* ---- a batch: runs[0..n_runs) on n_threads threads ----
   Each thread keeps up to four runs going as lanes (pool.width: its share of the runs, at
   most four; below three, one at a time) and evaluates their requests in one call of the right-hand side's lane-wise
   twin (@RHS4@); a lane whose run ends takes the next run of the batch.  Each lane's value is its own run's, bit for bit (the twin
   does the same operations lane by lane), so every run equals its single run. */
typedef struct { wip_run_t *runs; int n_runs; int next; long page; int width; } wip_pool_t;

static wip_run_t *wip_take(wip_pool_t *pool) {
  int i = __atomic_fetch_add(&pool->next, 1, __ATOMIC_SEQ_CST);
  if (i >= pool->n_runs) return NULL;
  wip_run_t *r = &pool->runs[i];
  /* a batch's blocks are new memory (a single run's reuses the last one's: there the
     call would only cost time) */
  if (r->Xout) wip_populate(r->Xout, (size_t) 7 * (size_t) r->ld, pool->page);
  if (r->Dout) wip_populate(r->Dout, (size_t) WIP_ND * (size_t) r->ld, pool->page);
  return r;
}

#ifndef WIP_SCALAR_RHS
/* the lanes' requests, in one call of @RHS4@ (it reads each lane's t, X, P, n where the
   lane keeps them and writes each lane's result where the lane waits for it) */
static void wip_run_lanes(wip_pool_t *pool, wip_work_t *wk, wip_lane_t *L, double *spare) {
  int active[4] = {0, 0, 0, 0};
  for (int l = 0; l < pool->width; l++) {
    wip_run_t *r;
    while (!active[l] && (r = wip_take(pool)) != NULL) active[l] = wip_lane_start(&L[l], r, wk);
  }
  for (;;) {
    int a0 = -1;
    for (int l = 0; l < 4; l++) if (active[l]) { a0 = l; break; }
    if (a0 < 0) break;
    const double *arg[16];
    double *res[4];
    for (int l = 0; l < 4; l++) {       /* an idle lane computes a copy of lane a0 */
      const wip_lane_t *A = &L[active[l] ? l : a0];
      arg[l] = &A->rq_t; arg[4 + l] = A->rq_y; arg[8 + l] = A->r->P; arg[12 + l] = A->n;
      res[l] = active[l] ? L[l].rq_out : spare;
    }
    @RHS4@(arg, res);
    for (int l = 0; l < 4; l++) {
      if (!active[l]) continue;
      L[l].nrhs++;
      active[l] = wip_lane_advance(&L[l], wk);
      wip_run_t *r;
      while (!active[l] && (r = wip_take(pool)) != NULL) active[l] = wip_lane_start(&L[l], r, wk);
    }
  }
}
#endif

static void *wip_worker(void *arg) {
  wip_pool_t *pool = arg;
  wip_work_t wk = {0, 0, 0, 0};
  wip_lane_t *L = malloc(4 * sizeof *L);
  if (!L || wip_work_init(&wk) != 0) {    /* no memory: each run as a single run (-1 each) */
    free(L); wip_work_free(&wk);
    wip_run_t *r;
    while ((r = wip_take(pool)) != NULL) @SYM@_run(r);
    return NULL;
  }
#ifndef WIP_SCALAR_RHS
  if (pool->width > 1) {
    double spare[WIP_NX];
    wip_run_lanes(pool, &wk, L, spare);
  }
#endif
  wip_run_t *r;                          /* one run at a time (a width of 1, or no memory) */
  while ((r = wip_take(pool)) != NULL) wip_run_scalar(r, &wk, L);
  free(L); wip_work_free(&wk);
  return NULL;
}

@THREADS@
WIP_EXPORT int @SYM@_batch(wip_run_t *runs, int n_runs, int n_threads) {
  if (n_threads < 1) n_threads = 1;
  if (n_threads > n_runs) n_threads = n_runs;
  /* lanes per thread: its share of the runs, at most four; a share below three runs one run
     at a time (one call of the twin costs about 2.7 scalar rhs calls, in place: 4 x 166 ns
     against 245 ns, so two lanes would be slower than two scalar calls) */
  int width = (n_runs + n_threads - 1) / n_threads;
  wip_pool_t pool = {runs, n_runs, 0, wip_page_size(), width > 4 ? 4 : width < 3 ? 1 : width};
  wip_on_threads(wip_worker, &pool, n_threads);
  return 0;
}

WIP_EXPORT int @SYM@_sizes(int *out) { out[0] = WIP_NX; out[1] = WIP_ND; out[2] = I_N;
  out[3] = (int) sizeof(wip_run_t); return 0; }
"""


def _sum(terms) -> str:
    """``c1 * K[j1][i] + c2 * K[j2][i] + ...`` of the nonzero (name, value, j) terms, in order."""
    return " + ".join(f"{name} * K[{j}][i]" for name, v, j in terms if v != 0.0)


#: the powers x^p as the dense output (``wip_dense``) and the fall search (``wip_fall_x``)
#: write them; the fall search's as it always did: x2 * x and x2 * x2
_FALL_POWER = {1: "x", 2: "x2", 3: "x2 * x", 4: "x2 * x2"}


def tableau_source(tab: Tableau) -> dict:
    """The text of each ``@...@`` of :data:`SOURCE` that the pair ``tab`` fills: its constants,
    its stages (one request of the right-hand side each, and the label the lane resumes at),
    its error and dense-output sums.  Every constant is written as the double it is
    (``repr``: the same number as C's ``p.0/q``), every sum in the tableau's order with its
    zero coefficients left out (the dense output keeps them, as it always did)."""
    s, npow = tab.stages, tab.powers
    if npow > max(_FALL_POWER):
        raise ValueError(f"tableau {tab.name}: a dense output of degree {npow} > {max(_FALL_POWER)}")
    const = [f"/* {tab.name}: the pair's tableau (wipcas.sim.integrators.tableaus) */"]
    const += [f"static const double C{k + 1} = {tab.c[k]!r};" for k in range(1, s) if tab.c[k] != 1.0]
    for k in range(1, s):
        const.append("static const double " + ", ".join(
            f"A{k + 1}{j + 1} = {v!r}" for j, v in enumerate(tab.a[k]) if v != 0.0) + ";")
    const.append("static const double " + ", ".join(
        f"B{j + 1} = {v!r}" for j, v in enumerate(tab.b) if v != 0.0) + ";")
    const.append("static const double " + ", ".join(
        f"E{j + 1} = {v!r}" for j, v in enumerate(tab.e) if v != 0.0) + ";")
    const.append(f"/* dense output: y(t_old + x h) = y_old + h sum_j Q[:, j] x^(j+1), Q = K^T PD "
                 f"(PD: {s + 1} x {npow}) */")
    const.append(f"static const double PD[{s + 1}][{npow}] = {{\n  "
                 + ",\n  ".join("{" + ", ".join(repr(v) for v in row) + "}" for row in tab.dense)
                 + "};")
    const.append(f"#define WIP_NK {s + 1}\n#define WIP_NPOW {npow}\n"
                 f"#define WIP_EXPO (-1.0 / {tab.error_order + 1}.0)\n"
                 f"#define WIP_H1_EXPO (1.0 / {tab.error_order + 1}.0)")
    stages = []
    for k in range(1, s):
        terms = [(f"A{k + 1}{j + 1}", v, j) for j, v in enumerate(tab.a[k])]
        t = "L->t + L->h" if tab.c[k] == 1.0 else f"L->t + C{k + 1} * L->h"
        stages += [f"    for (i = 0; i < WIP_NX; i++) ytmp[i] = y[i] + L->h * ({_sum(terms)});",
                   f"    WIP_REQUEST(PC_S{k + 1}, {t}, ytmp, K[{k}]);", f"s{k + 1}:"]
    terms = [(f"B{j + 1}", v, j) for j, v in enumerate(tab.b)]
    stages += [f"    for (i = 0; i < WIP_NX; i++) y_new[i] = y[i] + L->h * ({_sum(terms)});",
               f"    WIP_REQUEST(PC_S{s + 1}, L->t + L->h, y_new, K[{s}]);", f"s{s + 1}:"]
    powers = ", ".join(f"x{p} = x{p - 1 if p > 2 else ''} * x" for p in range(2, npow + 1))
    return {
        "@TABLEAU@": "\n".join(const),
        "@PC_STAGES@": ", ".join(f"PC_S{k}" for k in range(2, s + 2)),
        "@PC_CASES@": "".join(f"    case PC_S{k}: goto s{k};\n" for k in range(2, s + 2)),
        "@STAGES@": "\n".join(stages),
        "@ERR_SUM@": _sum([(f"E{j + 1}", v, j) for j, v in enumerate(tab.e)]),
        "@DENSE_P@": "const double " + ", ".join(f"p{q} = PD[{q}][j]" for q in range(s + 1)) + ";",
        "@DENSE_SUM@": " ".join(f"s += K[{q}][i] * p{q};" for q in range(s + 1)),
        "@DENSE_POWERS@": f"double {powers};" if powers else "",
        "@DENSE_POLY@": " + ".join(f"Q[{p - 1}][i] * {'x' if p == 1 else f'x{p}'}"
                                   for p in range(1, npow + 1)),
        "@FALL_POLY@": " + ".join(f"Q[{p - 1}][3] * {_FALL_POWER[p]}" for p in range(1, npow + 1)),
        "@SYM@": tab.symbol,
    }


def source(rhs: str, diag: str, nx: int, nd: int,
           diag4: tuple[str, str] | None = None, rhs4: tuple[str, str] | None = None,
           tableau: Tableau = DP5) -> str:
    """The driver of the pair ``tableau`` (:mod:`~wipcas.sim.integrators.tableaus`) for the
    generated functions ``rhs`` and ``diag`` (sizes ``nx``, ``nd``),
    to follow CasADi's C with :func:`preamble` in front; ``diag4``, ``rhs4``: (name, C) of
    the lane-wise twins (:mod:`wipcas.sim.integrators.lanes_c`, compiled with the same
    clones), else the rows' diagnostics are ``diag`` row by row and a batch runs one run at
    a time per thread."""
    lanes = "".join(d[1] for d in (diag4, rhs4) if d is not None)
    text = SOURCE
    for key, value in tableau_source(tableau).items():
        text = text.replace(key, value)
    text = (text.replace("@THREADS@", THREADS).replace("@LANES@", lanes)
            .replace("@RHS4@", rhs4[0] if rhs4 else "")
            .replace("@DIAG4@", diag4[0] if diag4 else "").replace("@RHS@", rhs)
            .replace("@DIAG@", diag).replace("@NX@", str(nx)).replace("@ND@", str(nd)))
    if diag4 is None:
        text = "\n#define WIP_SCALAR_DIAG 1" + text
    if rhs4 is None:
        text = "\n#define WIP_SCALAR_RHS 1" + text
    return text
