"""The C of the ``rk`` library: the closed loop's fixed RK4 step (``ClosedLoop.step``, CasADi's
C) called step after step in C, four runs per call of its lane-wise twin in a batch (see
:mod:`wipcas.sim.integrators.rk`).

The step is the one the CasADi chunks of ``rk`` accumulate (``mapaccum``): RK4 of
``casadi.simpleRK`` with the freeze, the kick and the diagnostics at the step's start, in one
SX function with common subexpressions merged -- so the diagnostics of a grid row share the
controller's arithmetic with the step's first stage.  The driver keeps the chunks' rules:
``total = n_out m + 1`` steps (the last one gives the diagnostics at t_end), grid row k is
the state after step ``k m - 1`` and the diagnostics at the start of step ``k m``, the noise
sample of step j is ``min(j // m_noise, n_samples - 1)``, the kick is added after step
``kick_step``, and a run ends at the first row k >= 1 whose state has fallen (|theta| >= the
fall angle) or diverged (a state not finite or above the limit; a fall at the same row
wins), once row k's diagnostics are made.  The wall-clock budget is checked every 256 steps.

Template fields: ``@NZ@`` (1 + states), ``@NP@`` (parameters), ``@ND@`` (diagnostics),
``@STEP@`` (CasADi's step function) and ``@STEP4@`` (its twin, whose C goes in at
``@LANES@``).
"""

from wipcas.sim.integrators.dopri5_c import THREADS

#: the driver (the library's content hash covers it)
SOURCE = r"""
/* ---- wipcas rk library driver (wipcas.sim.integrators.rk_c) ---- */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <pthread.h>

#define WIP_NZ @NZ@
#define WIP_NP @NP@
#define WIP_ND @ND@
#define WIP_EXPORT __attribute__((visibility("default")))

enum { RK_COMPLETED = 0, RK_FELL = 1, RK_DIVERGED = 2, RK_BUDGET = 4 };

typedef struct {
  const double *P;           /* WIP_NP */
  const double *Z0;          /* WIP_NZ: step counter 0, then the state */
  int n_out, m;              /* grid rows 0..n_out; steps per output interval */
  long long total;           /* steps: n_out m + 1 */
  const double *noise;       /* n_samples x 7, or NULL (no noise) */
  long long n_samples, m_noise;
  long long kick_step;       /* the step after which kick is added to theta_dot (-1: none) */
  double kick, max_wall_s, fall_angle, div_limit;
  double *X;                 /* (n_out + 1) x 7, row by row */
  double *D;                 /* (n_out + 1) x WIP_ND, row by row */
  double *info;              /* [stop, k] */
} wip_rk_t;

/* one run in progress (a lane of a batch thread) */
typedef struct {
  wip_rk_t *r;
  long long j, end_k;        /* the next step; the row an event ended the run at (-1: none) */
  int stop;
  double deadline;
  double Z[WIP_NZ], Zn[WIP_NZ], Pn[WIP_NP], Dn[WIP_ND > 0 ? WIP_ND : 1], U[8];
} wip_rk_lane_t;

static double wip_rk_now(void) {
  struct timespec ts; clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double) ts.tv_sec + 1e-9 * (double) ts.tv_nsec;
}

static void wip_rk_start(wip_rk_lane_t *L, wip_rk_t *r) {
  L->r = r; L->j = 0; L->end_k = -1; L->stop = RK_COMPLETED;
  L->deadline = wip_rk_now() + r->max_wall_s;
  memcpy(L->Z, r->Z0, sizeof L->Z);
  for (int i = 0; i < 7; i++) r->X[i] = r->Z0[1 + i];
  r->info[0] = RK_COMPLETED; r->info[1] = r->n_out;
}

/* the inputs of the lane's next step: its noise sample and kick */
static void wip_rk_inputs(wip_rk_lane_t *L) {
  const wip_rk_t *r = L->r;
  if (r->noise) {
    long long s = L->j / r->m_noise;
    if (s > r->n_samples - 1) s = r->n_samples - 1;
    memcpy(L->U, r->noise + 7 * s, 7 * sizeof(double));
  } else {
    memset(L->U, 0, 7 * sizeof(double));
  }
  L->U[7] = L->j == r->kick_step ? r->kick : 0.0;
}

/* after the lane's step j (Zn, Dn): its rows and events; 0 once the run has ended */
static int wip_rk_after(wip_rk_lane_t *L) {
  wip_rk_t *r = L->r;
  const long long j = L->j;
  if (j % r->m == 0 && j / r->m <= r->n_out) {      /* diagnostics at the start of row k's step */
    const long long k = j / r->m;
    memcpy(r->D + (size_t) k * WIP_ND, L->Dn, WIP_ND * sizeof(double));
    if (k == L->end_k) {
      r->info[0] = L->stop; r->info[1] = (double) k;
      return 0;
    }
  }
  if ((j + 1) % r->m == 0 && (j + 1) / r->m <= r->n_out && L->end_k < 0) {
    const long long k = (j + 1) / r->m;              /* the state at grid row k */
    double *x = r->X + (size_t) k * 7;
    int bad = 0;
    for (int i = 0; i < 7; i++) {
      x[i] = L->Zn[1 + i];
      if (!(fabs(x[i]) <= r->div_limit)) bad = 1;
    }
    if (fabs(x[3]) >= r->fall_angle) { L->end_k = k; L->stop = RK_FELL; }
    else if (bad) { L->end_k = k; L->stop = RK_DIVERGED; }
  }
  memcpy(L->Z, L->Zn, sizeof L->Z);
  L->j = j + 1;
  if (L->j >= r->total) return 0;                    /* completed (rows 0..n_out) */
  if ((L->j & 255) == 0 && wip_rk_now() > L->deadline) {
    long long k_last = (L->j - 1) / r->m;          /* (a pending event's row lies after it) */
    if (k_last > r->n_out) k_last = r->n_out;
    r->info[0] = RK_BUDGET; r->info[1] = (double) k_last;
    return 0;
  }
  return 1;
}

static int wip_rk_work(casadi_int **iw, casadi_real **w, const casadi_real ***arg, casadi_real ***res) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  *iw = 0; *w = 0; *arg = 0; *res = 0;
  @STEP@_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  *arg = malloc((size_t) (sz_arg + 1) * sizeof(**arg));
  *res = malloc((size_t) (sz_res + 1) * sizeof(**res));
  *iw = malloc((size_t) (sz_iw + 1) * sizeof(**iw));
  *w = malloc((size_t) (sz_w + 1) * sizeof(**w));
  return (*arg && *res && *iw && *w) ? 0 : -1;
}

/* one run, the step by @STEP@ */
static int wip_rk_scalar(wip_rk_t *r, wip_rk_lane_t *L) {
  casadi_int *iw; casadi_real *w; const casadi_real **arg; casadi_real **res;
  if (wip_rk_work(&iw, &w, &arg, &res) != 0) {
    free(iw); free(w); free(arg); free(res);
    r->info[0] = -1;                     /* no memory: the caller raises MemoryError */
    return -1;
  }
  wip_rk_start(L, r);
  do {
    wip_rk_inputs(L);
    arg[0] = L->Z; arg[1] = r->P; arg[2] = L->U;
    res[0] = L->Zn; res[1] = L->Pn; res[2] = L->Dn;
    @STEP@(arg, res, iw, w, 0);
  } while (wip_rk_after(L));
  free(iw); free(w); free(arg); free(res);
  return 0;
}

WIP_EXPORT int wip_rk_run(wip_rk_t *r) {
  wip_rk_lane_t *L = malloc(sizeof *L);
  if (!L) { r->info[0] = -1; return -1; }
  int rc = wip_rk_scalar(r, L);
  free(L);
  return rc;
}

/* The step's twin is compiled once, for AVX2 (where the compiler targets x86-64; a machine
   without AVX2 runs a batch one run at a time: the twin's vectors there would cost more than
   four scalar steps), and the scalar step once, for the baseline (no clones): the step's
   5,169 operations make this the largest library wipcas compiles, measured 1.9 s for the
   scalar step and 4.5 s for the twin per copy, 9-12 s with both in two clones. */
#if defined(__x86_64__) && defined(__GNUC__)
#define WIP_RK_TWIN __attribute__((target("avx2")))
static int wip_rk_twin_ok(void) { __builtin_cpu_init(); return __builtin_cpu_supports("avx2"); }
#else
#define WIP_RK_TWIN
static int wip_rk_twin_ok(void) { return 1; }
#endif
@LANES@
/* ---- a batch: runs[0..n_runs) on n_threads threads, each thread four runs at a time
   through @STEP4@ (the same operations lane by lane as @STEP@: each run equals its single
   run bit for bit); a lane whose run ends takes the next run ---- */
typedef struct { wip_rk_t *runs; int n_runs; int next; int width; } wip_rk_pool_t;

static wip_rk_t *wip_rk_take(wip_rk_pool_t *pool) {
  int i = __atomic_fetch_add(&pool->next, 1, __ATOMIC_SEQ_CST);
  return i < pool->n_runs ? &pool->runs[i] : NULL;
}

#ifndef WIP_RK_SCALAR_STEP
static void wip_rk_lanes(wip_rk_pool_t *pool, wip_rk_lane_t *L, wip_rk_lane_t *spare) {
  int active[4] = {0, 0, 0, 0};
  for (int l = 0; l < 4; l++) {
    wip_rk_t *r = wip_rk_take(pool);
    if (r) { wip_rk_start(&L[l], r); active[l] = 1; }
  }
  for (;;) {
    int a0 = -1;
    for (int l = 0; l < 4; l++) if (active[l]) { a0 = l; break; }
    if (a0 < 0) break;
    const double *arg[12];
    double *res[12];
    for (int l = 0; l < 4; l++) if (active[l]) wip_rk_inputs(&L[l]);
    for (int l = 0; l < 4; l++) {      /* an idle lane computes a copy of lane a0 */
      wip_rk_lane_t *A = &L[active[l] ? l : a0], *O = active[l] ? &L[l] : spare;
      arg[l] = A->Z; arg[4 + l] = A->r->P; arg[8 + l] = A->U;
      res[l] = O->Zn; res[4 + l] = O->Pn; res[8 + l] = O->Dn;
    }
    @STEP4@(arg, res);
    for (int l = 0; l < 4; l++) {
      if (!active[l] || wip_rk_after(&L[l])) continue;
      wip_rk_t *r = wip_rk_take(pool);
      active[l] = r != NULL;
      if (r) wip_rk_start(&L[l], r);
    }
  }
}
#endif

static void *wip_rk_worker(void *arg) {
  wip_rk_pool_t *pool = arg;
  wip_rk_lane_t *L = malloc(5 * sizeof *L);
  wip_rk_t *r;
  if (!L) {                              /* no memory: each run as a single run */
    while ((r = wip_rk_take(pool)) != NULL) wip_rk_run(r);
    return NULL;
  }
#ifndef WIP_RK_SCALAR_STEP
  if (pool->width > 1) wip_rk_lanes(pool, L, &L[4]);
#endif
  while ((r = wip_rk_take(pool)) != NULL) wip_rk_scalar(r, L);
  free(L);
  return NULL;
}

@THREADS@
WIP_EXPORT int wip_rk_batch(wip_rk_t *runs, int n_runs, int n_threads) {
  if (n_threads < 1) n_threads = 1;
  if (n_threads > n_runs) n_threads = n_runs;
  /* four lanes for a share of three runs or more (as the dopri5 batch) */
  int share = (n_runs + n_threads - 1) / n_threads;
#ifndef WIP_RK_SCALAR_STEP
  wip_rk_pool_t pool = {runs, n_runs, 0, share >= 3 && wip_rk_twin_ok() ? 4 : 1};
#else
  wip_rk_pool_t pool = {runs, n_runs, 0, 1};
  (void) share;
#endif
  wip_on_threads(wip_rk_worker, &pool, n_threads);
  return 0;
}

WIP_EXPORT int wip_rk_sizes(int *out) { out[0] = WIP_NZ; out[1] = WIP_NP; out[2] = WIP_ND;
  out[3] = (int) sizeof(wip_rk_t); return 0; }
"""


def source(step: str, nz: int, n_p: int, nd: int, step4: tuple[str, str] | None = None) -> str:
    """The driver for CasADi's step function ``step`` (sizes ``nz``, ``n_p``, ``nd``), to
    follow its C with :func:`~wipcas.sim.integrators.dopri5_c.preamble` in front; ``step4``:
    (name, C) of its lane-wise twin, else a batch runs one run at a time per thread."""
    text = (SOURCE.replace("@THREADS@", THREADS).replace("@LANES@", step4[1] if step4 else "")
            .replace("@STEP4@", step4[0] if step4 else "").replace("@STEP@", step)
            .replace("@NZ@", str(nz)).replace("@NP@", str(n_p)).replace("@ND@", str(nd)))
    return text if step4 else "\n#define WIP_RK_SCALAR_STEP 1" + text
