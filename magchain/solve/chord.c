/* The chord Newton iteration of a continuation step, compiled (magchain.solve.chord).
 *
 * The same iteration as magchain.solve.newton.NewtonSolver._newton_on, operation for operation,
 * on the model's compiled functions `kkt` and `residual` (CasADi's generated C, called through
 * the pointers of the library they were loaded from) and on LAPACK's dgetrf and dgetrs (the ones
 * SciPy's own wrappers call, through the pointers scipy.linalg.cython_lapack exports): the
 * residual of the KKT conditions on the active rows, a chord step with the factorization it was
 * given, a true Newton step (the KKT matrix of the point reached, factorized) when the residual
 * stopped falling fast or the chord step is too long.
 *
 * The KKT matrix [[H, A_I'], [A_I, 0]] (n = nx + na rows) is assembled column-major from the
 * compressed-column nonzeros of the Hessian H (nx, nx) and of the constraint Jacobian (ng, nx),
 * whose active rows I are given; the residual's outputs and the KKT function's are read in
 * CasADi's sparsity format ({nrow, ncol, colind[ncol + 1], row[nnz]}, or {nrow, ncol, 1} for a
 * dense one).
 */
#include <math.h>
#include <string.h>

#include "casadi_call.h"
#include "linalg.h"

/* pointers, in this order: kkt's eval, work, sparsity_out, checkout, release; the same of
 * residual; dgetrf; dgetrs; the five of shape; dpotrf */
enum { MC_POINTERS = 18 };

enum {
    MC_CONVERGED = 0,
    MC_NON_FINITE = 1,
    MC_NO_CONVERGENCE = 2,
    MC_SINGULAR = 3,
    MC_TOO_LONG = 4,
    MC_BAD_CALL = 5 /* arguments out of range, or a function that failed to evaluate */
};

typedef struct {
    mc_function kkt, residual, shape;
    mc_getrf getrf;
    mc_getrs getrs;
    mc_potrf potrf;
} mc_ops;

static void mc_load(void *const *p, mc_ops *o) {
    mc_function_load(p, &o->kkt);
    mc_function_load(p + 5, &o->residual);
    o->getrf = (mc_getrf)p[10];
    o->getrs = (mc_getrs)p[11];
    mc_function_load(p + 12, &o->shape);
    o->potrf = (mc_potrf)p[17];
}

static mc_sizes mc_function_sizes(const mc_ops *o) {
    const mc_function *fs[3] = {&o->kkt, &o->residual, &o->shape};
    return mc_largest_work(fs, 3);
}

typedef struct {
    mc_ops o;
    int nx, ng, na, n;
    const int *idx;
    int *pos;         /* place of each constraint among the active rows, -1 if inactive */
    const double *p;
    const double **arg;
    double **res;
    mc_int *iw;
    double *w;
    double *hnz, *jnz, *gradnz, *gnz; /* nonzeros of the outputs */
} mc_state;

static int mc_call(const mc_function *f, mc_state *s) {
    return mc_evaluate(f, s->arg, s->res, s->iw, s->w);
}

/* ∇L (nx) and g (ng) at (x, p, lam) */
static int mc_residual(mc_state *s, const double *x, const double *lam, double *grad,
                       double *g) {
    s->arg[0] = x;
    s->arg[1] = s->p;
    s->arg[2] = lam;
    s->res[0] = s->gradnz;
    s->res[1] = s->gnz;
    if (mc_call(&s->o.residual, s)) return 1;
    mc_dense(s->o.residual.sparsity_out(0), s->gradnz, grad);
    mc_dense(s->o.residual.sparsity_out(1), s->gnz, g);
    return 0;
}

/* Whether the pivots of an LU factorization say the matrix is numerically singular
 * (magchain.solve.kkt._singular). */
static int mc_singular(const double *lu, int n) {
    double dmin = INFINITY, dmax = -INFINITY;
    for (int i = 0; i < n; ++i) {
        double d = fabs(lu[i + (size_t)i * n]);
        if (!isfinite(d)) return 1;
        if (d < dmin) dmin = d;
        if (d > dmax) dmax = d;
    }
    if (n == 0) return 0;
    return dmin <= 1e-13 * (dmax > 1.0 ? dmax : 1.0);
}

static void mc_scatter_matrix(const mc_int *sp, const double *nz, double *dense, mc_int ld,
                              const int *pos, int shift, int transpose) {
    mc_int ncol = sp[1];
    if (sp[2] == 1) { /* dense */
        for (mc_int j = 0; j < ncol; ++j)
            for (mc_int i = 0; i < sp[0]; ++i) {
                double v = nz[i + j * sp[0]];
                if (pos == 0) {
                    dense[i + j * ld] = v;
                } else if (pos[i] >= 0) {
                    dense[shift + pos[i] + j * ld] = v;
                    if (transpose) dense[j + (shift + pos[i]) * ld] = v;
                }
            }
        return;
    }
    const mc_int *colind = sp + 2, *row = sp + 3 + ncol;
    for (mc_int j = 0; j < ncol; ++j)
        for (mc_int k = colind[j]; k < colind[j + 1]; ++k) {
            mc_int i = row[k];
            double v = nz[k];
            if (pos == 0) {
                dense[i + j * ld] = v;
            } else if (pos[i] >= 0) {
                dense[shift + pos[i] + j * ld] = v;
                if (transpose) dense[j + (shift + pos[i]) * ld] = v;
            }
        }
}

/* The KKT matrix of the active rows from the nonzeros in hnz and jnz, LU-factorized into lu,
 * piv (1-based); 1 when it is singular, else 0. */
static int mc_assemble_factor(mc_state *s, double *lu, int *piv) {
    int n = s->n, nx = s->nx, info = 0;
    memset(lu, 0, (size_t)n * n * sizeof(double));
    mc_scatter_matrix(s->o.kkt.sparsity_out(0), s->hnz, lu, n, 0, 0, 0);
    mc_scatter_matrix(s->o.kkt.sparsity_out(1), s->jnz, lu, n, s->pos, nx, 1);
    s->o.getrf(&n, &n, lu, &n, piv, &info);
    return info != 0 || mc_singular(lu, n);
}

/* The KKT function at (x, s->p, lam): the Hessian's and the Jacobian's nonzeros into hnz and
 * jnz, g's into gk when it is not 0; nonzero when it fails to evaluate. */
static int mc_kkt(mc_state *s, const double *x, const double *lam, double *gk) {
    static const double one = 1.0;
    s->arg[0] = x;
    s->arg[1] = s->p;
    s->arg[2] = &one;
    s->arg[3] = lam;
    s->res[0] = s->hnz;
    s->res[1] = s->jnz;
    s->res[2] = gk;
    return mc_call(&s->o.kkt, s);
}

/* The KKT matrix of the active rows at (x, p, lam), LU-factorized into lu, piv (1-based);
 * 1 when it is singular, 2 when the KKT function fails to evaluate, else 0. */
static int mc_fresh_factor(mc_state *s, const double *x, const double *lam, double *lu,
                           int *piv) {
    if (mc_kkt(s, x, lam, 0)) return 2;
    return mc_assemble_factor(s, lu, piv);
}

/* magchain.solve.newton._short: a finite step that changes no variable by more than max_step */
static int mc_short(const double *step, int n, int nx, double max_step) {
    double longest = 0.0;
    for (int i = 0; i < n; ++i) {
        if (!isfinite(step[i])) return 0;
        if (i < nx && fabs(step[i]) > longest) longest = fabs(step[i]);
    }
    return longest <= max_step;
}

enum { MC_SHAPE_OUTPUTS = 5 }; /* positions, dipoles, tip, energy terms, g */
enum { MC_LEG_OUTPUTS = 8 };   /* those, then the solution's Hessian, Jacobian and g */

/* Where the work arrays of every call of this file go: offsets into the reals and the
 * integers (the leg's layout; the chord iteration and the prediction use part of it). */
typedef struct {
    mc_int w, hnz, jnz, gknz, gradnz, gnz, shnz[MC_SHAPE_OUTPUTS], vec, lu, m, a, n_real;
    mc_int iw, pos, piv, idx, n_int, n_ptr;
} mc_leg_layout;

static mc_leg_layout mc_leg_plan(const mc_ops *o, int nx, int ng) {
    mc_sizes sz = mc_function_sizes(o);
    mc_int n = (mc_int)nx + ng;
    mc_leg_layout L;
    L.w = 0;
    L.hnz = sz.n_w;
    L.jnz = L.hnz + mc_nnz(o->kkt.sparsity_out(0));
    L.gknz = L.jnz + mc_nnz(o->kkt.sparsity_out(1));
    L.gradnz = L.gknz + mc_nnz(o->kkt.sparsity_out(2));
    L.gnz = L.gradnz + mc_nnz(o->residual.sparsity_out(0));
    mc_int at = L.gnz + mc_nnz(o->residual.sparsity_out(1));
    for (int k = 0; k < MC_SHAPE_OUTPUTS; ++k) {
        L.shnz[k] = at;
        at += mc_nnz(o->shape.sparsity_out(k));
    }
    L.vec = at;                    /* twelve vectors of n, and the predicted positions */
    L.lu = L.vec + 12 * n + mc_nnz(o->shape.sparsity_out(0));
    L.m = L.lu + n * n;            /* the certificate's matrix, and A'A */
    L.a = L.m + 2 * (mc_int)nx * nx; /* the active rows, dense */
    L.n_real = L.a + (mc_int)ng * nx;
    L.iw = 0;
    L.pos = sz.n_iw;
    L.piv = L.pos + ng;
    L.idx = L.piv + n;
    L.n_int = L.idx + ng;
    L.n_ptr = sz.n_arg + sz.n_res;
    return L;
}

/* The state of a call: the functions, the sizes and the work arrays laid out by mc_leg_plan
 * (the active rows are the caller's to set). */
static mc_leg_layout mc_leg_setup(mc_state *s, void *const *pointers, int nx, int ng,
                                  double *wr, mc_int *wi, void **wp) {
    mc_load(pointers, &s->o);
    mc_leg_layout L = mc_leg_plan(&s->o, nx, ng);
    mc_sizes sz = mc_function_sizes(&s->o);
    s->nx = nx;
    s->ng = ng;
    s->arg = (const double **)wp;
    s->res = (double **)(wp + sz.n_arg);
    s->iw = wi;
    s->w = wr;
    s->hnz = wr + L.hnz;
    s->jnz = wr + L.jnz;
    s->gradnz = wr + L.gradnz;
    s->gnz = wr + L.gnz;
    s->pos = (int *)(wi + L.pos);
    return L;
}

/* The work arrays every call of this file needs for a model of nx variables and ng
 * constraints: reals, integers (casadi_int) and pointers. */
MC_EXPORT int magchain_work(void *const *pointers, int nx, int ng, mc_int *n_real,
                                mc_int *n_int, mc_int *n_ptr) {
    mc_ops o;
    mc_load(pointers, &o);
    mc_leg_layout L = mc_leg_plan(&o, nx, ng);
    *n_real = L.n_real;
    *n_int = L.n_int;
    *n_ptr = L.n_ptr;
    return 0;
}

/* The state of a chord iteration or prediction on the active rows idx (na of them), at the
 * loads p; *vectors: work vectors of nx + ng. Nonzero when the sizes or rows are out of range. */
static int mc_setup(mc_state *s, void *const *pointers, int nx, int ng, int na, const int *idx,
                    const double *p, double *wr, mc_int *wi, void **wp, double **vectors) {
    mc_leg_layout L = mc_leg_setup(s, pointers, nx, ng, wr, wi, wp);
    s->na = na;
    s->n = nx + na;
    s->idx = idx;
    s->p = p;
    *vectors = wr + L.vec;
    if (na < 0 || na > ng || nx <= 0) return 1;
    for (int i = 0; i < ng; ++i) s->pos[i] = -1;
    for (int k = 0; k < na; ++k) {
        if (idx[k] < 0 || idx[k] >= ng) return 1;
        s->pos[idx[k]] = k;
    }
    return 0;
}

/* The tangent prediction of magchain.solve.forward.ForwardSolver.predict: the KKT matrix of
 * the dense row-major hess (nx, nx) and the rows idx of the dense row-major jac (ng, nx),
 * LU-factorized into lu and piv (1-based), and the step, its solution for the change of the KKT
 * conditions at x with multipliers lam from the loads p_from to p_to; g_to is g at p_to.
 * Returns MC_CONVERGED (0), MC_SINGULAR, or MC_BAD_CALL. */
MC_EXPORT int magchain_predict(void *const *pointers, int nx, int ng, int na, const int *idx,
                               const double *hess, const double *jac, const double *x,
                               const double *lam, const double *p_from, const double *p_to,
                               double *lu, int *piv, double *step, double *g_to, double *wr,
                               mc_int *wi, void **wp) {
    mc_state s;
    double *v;
    if (mc_setup(&s, pointers, nx, ng, na, idx, p_to, wr, wi, wp, &v)) return MC_BAD_CALL;
    int n = s.n, one = 1, info = 0;
    char trans = 'N';
    memset(lu, 0, (size_t)n * n * sizeof(double));
    for (int j = 0; j < nx; ++j)
        for (int i = 0; i < nx; ++i) lu[i + (size_t)j * n] = hess[(size_t)i * nx + j];
    for (int q = 0; q < na; ++q)
        for (int j = 0; j < nx; ++j) {
            double a = jac[(size_t)idx[q] * nx + j];
            lu[nx + q + (size_t)j * n] = a;
            lu[j + (size_t)(nx + q) * n] = a;
        }
    s.o.getrf(&n, &n, lu, &n, piv, &info);
    if (info != 0 || mc_singular(lu, n)) return MC_SINGULAR;
    double *grad_to = v, *grad_from = v + nx, *g_from = v + 2 * nx;
    if (mc_residual(&s, x, lam, grad_to, g_to)) return MC_BAD_CALL;
    s.p = p_from;
    if (mc_residual(&s, x, lam, grad_from, g_from)) return MC_BAD_CALL;
    for (int i = 0; i < nx; ++i) step[i] = -(grad_to[i] - grad_from[i]);
    for (int q = 0; q < na; ++q) step[nx + q] = -(g_to[idx[q]] - g_from[idx[q]]);
    s.o.getrs(&trans, &n, &one, lu, &n, piv, step, &n, &info);
    return MC_CONVERGED;
}

/* The chord iteration of magchain_chord on the state's active rows from (x, lam) at s->p;
 * r and step are work vectors of nx + ng. Returns one of the MC_ statuses. */
static int mc_chord_loop(mc_state *s, double *x, double *lam, const double *lbg, double *lu,
                         int *piv, double tol, int max_iter, double max_step, double ratio,
                         double *grad, double *g, int *iterations, double *r, double *step) {
    const int *idx = s->idx;
    int n = s->n, nx = s->nx, na = s->na, one = 1, info = 0;
    char trans = 'N';
    double last = INFINITY;
    *iterations = 0;
    for (int it = 0; it <= max_iter; ++it) {
        *iterations = it;
        if (mc_residual(s, x, lam, grad, g)) return MC_BAD_CALL;
        double res = 0.0;
        int finite = 1;
        for (int i = 0; i < nx; ++i) r[i] = grad[i];
        for (int k = 0; k < na; ++k) r[nx + k] = g[idx[k]] - lbg[idx[k]];
        for (int i = 0; i < n; ++i) {
            double a = fabs(r[i]);
            if (!isfinite(a)) finite = 0;
            if (a > res) res = a;
        }
        if (!finite) return MC_NON_FINITE;
        if (res <= tol) return MC_CONVERGED;
        if (it == max_iter) return MC_NO_CONVERGENCE;
        int fresh = res > ratio * last;
        if (fresh) {
            int f = mc_fresh_factor(s, x, lam, lu, piv);
            if (f) return f == 2 ? MC_BAD_CALL : MC_SINGULAR;
        }
        last = res;
        for (int i = 0; i < n; ++i) step[i] = -r[i];
        s->o.getrs(&trans, &n, &one, lu, &n, piv, step, &n, &info);
        if (!fresh && !mc_short(step, n, nx, max_step)) {
            /* too long a chord step (its matrix is that of another point): a true one */
            int f = mc_fresh_factor(s, x, lam, lu, piv);
            if (f) return f == 2 ? MC_BAD_CALL : MC_SINGULAR;
            for (int i = 0; i < n; ++i) step[i] = -r[i];
            s->o.getrs(&trans, &n, &one, lu, &n, piv, step, &n, &info);
        }
        if (!mc_short(step, n, nx, max_step)) return MC_TOO_LONG;
        for (int i = 0; i < nx; ++i) x[i] += step[i];
        for (int k = 0; k < na; ++k) lam[idx[k]] += step[nx + k];
    }
    return MC_NO_CONVERGENCE; /* not reached */
}

/* The chord iteration on the active rows idx (na of them) from (x, lam), with lu and piv
 * (1-based) the factorization of the chord's KKT matrix; x and lam are updated in place, and
 * lu and piv hold the factorization last used. On return grad and g are the residual at the
 * last point evaluated and *iterations the iteration count.
 * Returns one of the MC_ statuses. */
MC_EXPORT int magchain_chord(void *const *pointers, int nx, int ng, int na, const int *idx,
                             double *x, double *lam, const double *p, const double *lbg,
                             double *lu, int *piv, double tol, int max_iter, double max_step,
                             double ratio, double *grad, double *g, int *iterations,
                             double *wr, mc_int *wi, void **wp) {
    mc_state s;
    double *r;
    *iterations = 0;
    if (mc_setup(&s, pointers, nx, ng, na, idx, p, wr, wi, wp, &r)) return MC_BAD_CALL;
    return mc_chord_loop(&s, x, lam, lbg, lu, piv, tol, max_iter, max_step, ratio, grad, g,
                         iterations, r, r + (nx + ng));
}

/* ---- a whole continuation leg (magchain.solve.chord.ChordKernel.leg) ------------------------
 *
 * The leg of magchain.solve.continuation.continue_to that is accepted at once, as the default
 * method takes it: the tangent prediction from the start's KKT matrix (ForwardSolver.predict),
 * the chord iteration from it (NewtonSolver._newton_on), the checks of the active set, and the
 * distance from the prediction; the stability verdict is the Cholesky certificate of
 * magchain.solve.stability.certify_stable instead of the full test. Every other outcome is
 * returned as a status, and the caller takes the leg the default way.
 */

enum {
    MC_LEG_DONE = 0,        /* converged, accepted and certified stable */
    MC_LEG_SINGULAR = 1,    /* the start's KKT matrix is singular, or the prediction not finite */
    MC_LEG_ACTIVE = 2,      /* the active set changes (at the prediction, or at the solution) */
    MC_LEG_NEWTON = 3,      /* the chord iteration gave up */
    MC_LEG_UNCERTIFIED = 4, /* the certificate proves nothing */
    MC_LEG_JUMP = 5,        /* the solution is too far from the prediction */
    MC_LEG_BAD = 6          /* arguments out of range, or a function failed to evaluate */
};

/* The leg's settings, in this order. */
enum {
    MC_S_TOL,        /* Newton's residual tolerance */
    MC_S_MAX_STEP,   /* longest Newton step in a scaled variable */
    MC_S_RATIO,      /* CHORD_RATIO */
    MC_S_FEAS_TOL,   /* largest constraint violation */
    MC_S_JUMP,       /* farthest a sphere may end from where the prediction put it (m) */
    MC_S_GAP,        /* ACTIVE_GAP */
    MC_S_MULT,       /* ACTIVE_MULTIPLIER */
    MC_S_STABLE,     /* STABLE_EIGENVALUE */
    MC_S_MARGIN,     /* CERTIFY_MARGIN */
    MC_S_PENALTY1,   /* the two CERTIFY_PENALTIES */
    MC_S_PENALTY2,
    MC_S_CERTIFY,    /* 1: the certificate is the verdict; 0: the caller tests (outputs 5-7) */
    MC_N_SETTINGS
};

/* magchain.solve.stability.active_set: every equality, and each inequality whose gap is below
 * the gap setting, or whose multiplier exceeds both the multiplier setting and its gap
 * (mc_is_active: constraint i; mc_active_set: the active rows into idx, their count returned). */
static int mc_is_active(int i, int n_eq, double g, double lbg, double lam, const double *set) {
    if (i < n_eq) return 1;
    double gap = g - lbg, l = fabs(lam);
    return gap < set[MC_S_GAP] || (l > set[MC_S_MULT] && l >= gap);
}

static int mc_active_set(const double *g, const double *lbg, const double *lam, int ng, int n_eq,
                         const double *set, int *idx) {
    int na = 0;
    for (int i = 0; i < ng; ++i)
        if (mc_is_active(i, n_eq, g[i], lbg[i], lam[i], set)) idx[na++] = i;
    return na;
}

enum {
    MC_NEWTON_OPENS = 6,   /* converged with an active inequality pulling: a contact opens */
    MC_NEWTON_VIOLATED = 7 /* converged with a constraint violated: a contact closes */
};

/* Whether the active rows hold at a converged point with multipliers lam and constraint values
 * g (NewtonSolver._newton_on): 0, or MC_NEWTON_OPENS when an active inequality pulls, or
 * MC_NEWTON_VIOLATED when a constraint is violated (ForwardSolver.violation). */
static int mc_set_holds(const mc_state *s, const double *lam, const double *g, const double *lbg,
                        int n_eq, const double *set) {
    for (int k = 0; k < s->na; ++k)
        if (s->idx[k] >= n_eq && lam[s->idx[k]] > set[MC_S_MULT]) return MC_NEWTON_OPENS;
    double violation = 0.0;
    for (int i = 0; i < s->ng; ++i) {
        double d = i < n_eq ? fabs(g[i]) : lbg[i] - g[i];
        if (d > violation) violation = d;
    }
    return violation > set[MC_S_FEAS_TOL] ? MC_NEWTON_VIOLATED : 0;
}

/* Every output of shape at (x, s->p) as nonzeros into nz[k]. */
static int mc_shape(mc_state *s, const double *x, double *const *nz) {
    s->arg[0] = x;
    s->arg[1] = s->p;
    for (int k = 0; k < MC_SHAPE_OUTPUTS; ++k) s->res[k] = nz[k];
    return mc_call(&s->o.shape, s);
}

/* The Cholesky certificate of magchain.solve.stability.certify_stable on the KKT nonzeros in
 * hnz and jnz and the state's active rows: 1 when it proves the reduced Hessian positive
 * definite, 0 when it proves nothing. m, ata and c are nx * nx, a is na * nx of work. */
static int mc_certify(mc_state *s, const double *set, double *m, double *ata, double *a,
                      double *c) {
    int nx = s->nx, na = s->na;
    const mc_int *hsp = s->o.kkt.sparsity_out(0);
    mc_int hn = mc_nnz(hsp);
    for (mc_int k = 0; k < hn; ++k)
        if (!isfinite(s->hnz[k])) return 0;
    mc_dense(hsp, s->hnz, m);
    double scale = mc_hessian_scale(m, nx);
    mc_symmetrize(m, nx);
    /* the active rows, row by row (a[q * nx + j]), their smallest squared norm and A'A */
    memset(a, 0, (size_t)na * nx * sizeof(double));
    const mc_int *jsp = s->o.kkt.sparsity_out(1);
    if (jsp[2] == 1) {
        for (int j = 0; j < nx; ++j)
            for (int i = 0; i < s->ng; ++i)
                if (s->pos[i] >= 0) a[(size_t)s->pos[i] * nx + j] = s->jnz[i + (size_t)j * s->ng];
    } else {
        const mc_int *colind = jsp + 2, *row = jsp + 3 + jsp[1];
        for (int j = 0; j < nx; ++j)
            for (mc_int k = colind[j]; k < colind[j + 1]; ++k)
                if (s->pos[row[k]] >= 0) a[(size_t)s->pos[row[k]] * nx + j] = s->jnz[k];
    }
    double row_sq = na ? INFINITY : 1.0;
    memset(ata, 0, (size_t)nx * nx * sizeof(double));
    for (int q = 0; q < na; ++q) {
        const double *r = a + (size_t)q * nx;
        double sq = 0.0;
        for (int i = 0; i < nx; ++i) {
            if (r[i] == 0.0) continue;
            sq += r[i] * r[i];
            for (int j = 0; j < nx; ++j)
                if (r[j] != 0.0) ata[i + (size_t)j * nx] += r[i] * r[j];
        }
        if (sq < row_sq) row_sq = sq;
    }
    if (!(row_sq > 0.0)) return 0;
    const double penalties[2] = {set[MC_S_PENALTY1], set[MC_S_PENALTY2]};
    for (int t = 0; t < 2; ++t) {
        double rho = penalties[t] * scale / row_sq, dmax = -INFINITY;
        for (size_t k = 0; k < (size_t)nx * nx; ++k) c[k] = m[k] + rho * ata[k];
        for (int i = 0; i < nx; ++i)
            if (c[i + (size_t)i * nx] > dmax) dmax = c[i + (size_t)i * nx];
        double tau = set[MC_S_MARGIN] * dmax;
        if (tau < 10.0 * set[MC_S_STABLE]) tau = 10.0 * set[MC_S_STABLE];
        for (int i = 0; i < nx; ++i) c[i + (size_t)i * nx] -= tau;
        char uplo = 'U';
        int info = 0, n = nx;
        s->o.potrf(&uplo, &n, c, &n, &info);
        if (info == 0) return 1;
    }
    return 0;
}

/* One leg of a continuation from the equilibrium (x, lam) at the loads p_from to the loads
 * p_to (module section above). fresh: evaluate the KKT matrix of the start; 0: the work arrays
 * hold it from the previous leg this call returned MC_LEG_DONE for, whose solution the start
 * is. On MC_LEG_DONE, x and lam are the solution, *iterations its Newton iterations, *moved
 * the largest distance of a sphere from where the prediction put it (m), rows[0 .. *n_rows)
 * the active rows Newton solved on, and out[k] the k-th output of shape at the solution,
 * dense column-major; without the certificate (settings), out[5], out[6] and out[7] are the
 * Hessian, the Jacobian and g of the KKT function there, dense column-major, for the caller's
 * test. The work arrays then hold that KKT matrix for the next leg. Any other status leaves
 * x, lam, rows and out undefined. */
MC_EXPORT int magchain_leg(void *const *pointers, int nx, int ng, int n_eq, double *x,
                           double *lam, const double *p_from, const double *p_to,
                           const double *lbg, const double *set, int max_iter, int fresh,
                           int *iterations, double *moved, int *rows, int *n_rows,
                           double *const *out, double *wr, mc_int *wi, void **wp) {
    mc_state s;
    *iterations = 0;
    *moved = INFINITY;
    if (nx <= 0 || ng < 0 || n_eq < 0 || n_eq > ng || max_iter < 0) return MC_LEG_BAD;
    mc_leg_layout L = mc_leg_setup(&s, pointers, nx, ng, wr, wi, wp);
    double *gknz = wr + L.gknz, *shnz[MC_SHAPE_OUTPUTS];
    for (int k = 0; k < MC_SHAPE_OUTPUTS; ++k) shnz[k] = wr + L.shnz[k];
    mc_int nv = (mc_int)nx + ng;
    double *v = wr + L.vec;
    double *r = v, *step = v + nv, *grad = v + 2 * nv, *g = v + 3 * nv, *gk = v + 4 * nv;
    double *grad_to = v + 5 * nv, *grad_from = v + 6 * nv, *g_to = v + 7 * nv;
    double *g_from = v + 8 * nv, *glin = v + 9 * nv, *x_pred = v + 10 * nv;
    double *pos_pred = v + 12 * nv;
    double *lu = wr + L.lu, *m = wr + L.m, *ata = m + (size_t)nx * nx, *a = wr + L.a;
    int *piv = (int *)(wi + L.piv), *idx = (int *)(wi + L.idx);

    /* the start's KKT matrix, its active rows (ForwardSolver.predict), factorized */
    s.p = p_from;
    if (fresh && mc_kkt(&s, x, lam, gknz)) return MC_LEG_BAD;
    mc_dense(s.o.kkt.sparsity_out(2), gknz, gk);
    int na = mc_active_set(gk, lbg, lam, ng, n_eq, set, idx);
    if (na > nx) return MC_LEG_ACTIVE;
    s.na = na;
    s.n = nx + na;
    s.idx = idx;
    for (int i = 0; i < ng; ++i) s.pos[i] = -1;
    for (int k = 0; k < na; ++k) s.pos[idx[k]] = k;
    if (mc_assemble_factor(&s, lu, piv)) return MC_LEG_SINGULAR;

    /* the tangent prediction */
    int n = s.n, one = 1, info = 0;
    char trans = 'N';
    s.p = p_to;
    if (mc_residual(&s, x, lam, grad_to, g_to)) return MC_LEG_BAD;
    s.p = p_from;
    if (mc_residual(&s, x, lam, grad_from, g_from)) return MC_LEG_BAD;
    for (int i = 0; i < nx; ++i) step[i] = -(grad_to[i] - grad_from[i]);
    for (int q = 0; q < na; ++q) step[nx + q] = -(g_to[idx[q]] - g_from[idx[q]]);
    s.o.getrs(&trans, &n, &one, lu, &n, piv, step, &n, &info);
    for (int i = 0; i < n; ++i)
        if (!isfinite(step[i])) return MC_LEG_SINGULAR;
    for (int i = 0; i < nx; ++i) x[i] += step[i];
    for (int q = 0; q < na; ++q) lam[idx[q]] += step[nx + q];
    memcpy(x_pred, x, (size_t)nx * sizeof(double));

    /* Newton's active set at the prediction, from the linearized g there (the start's Jacobian
     * times the move), must be the same */
    memcpy(glin, g_to, (size_t)ng * sizeof(double));
    {
        const mc_int *jsp = s.o.kkt.sparsity_out(1);
        if (jsp[2] == 1) {
            for (int j = 0; j < nx; ++j)
                for (int i = 0; i < ng; ++i) glin[i] += s.jnz[i + (size_t)j * ng] * step[j];
        } else {
            const mc_int *colind = jsp + 2, *row = jsp + 3 + jsp[1];
            for (int j = 0; j < nx; ++j)
                for (mc_int k = colind[j]; k < colind[j + 1]; ++k) glin[row[k]] += s.jnz[k] * step[j];
        }
    }
    for (int i = 0; i < ng; ++i) {
        int active = mc_is_active(i, n_eq, glin[i], lbg[i], lam[i], set);
        if (active != (s.pos[i] >= 0)) return MC_LEG_ACTIVE;
        if (!active) lam[i] = 0.0; /* NewtonSolver._newton_on */
    }

    /* the chord iteration at p_to */
    s.p = p_to;
    int status = mc_chord_loop(&s, x, lam, lbg, lu, piv, set[MC_S_TOL], max_iter,
                               set[MC_S_MAX_STEP], set[MC_S_RATIO], grad, g, iterations, r, step);
    if (status == MC_BAD_CALL) return MC_LEG_BAD;
    if (status != MC_CONVERGED) return MC_LEG_NEWTON;
    if (mc_set_holds(&s, lam, g, lbg, n_eq, set)) return MC_LEG_ACTIVE;

    /* the solution's KKT matrix: its certificate, and the next leg's start */
    if (mc_kkt(&s, x, lam, gknz)) return MC_LEG_BAD;
    int certify = set[MC_S_CERTIFY] != 0.0;
    if (certify && !mc_certify(&s, set, m, ata, a, lu)) return MC_LEG_UNCERTIFIED;

    /* the distance from the prediction, and the solution's shape */
    if (mc_shape(&s, x_pred, shnz)) return MC_LEG_BAD;
    const mc_int *psp = s.o.shape.sparsity_out(0);
    mc_dense(psp, shnz[0], pos_pred);
    if (mc_shape(&s, x, shnz)) return MC_LEG_BAD;
    for (int k = 0; k < MC_SHAPE_OUTPUTS; ++k)
        mc_dense(s.o.shape.sparsity_out(k), shnz[k], out[k]);
    mc_int spheres = psp[0];
    double far = 0.0;
    for (mc_int i = 0; i < spheres; ++i) {
        double d2 = 0.0;
        for (mc_int c = 0; c < psp[1]; ++c) {
            double d = out[0][i + c * spheres] - pos_pred[i + c * spheres];
            d2 += d * d;
        }
        double d = sqrt(d2);
        if (!(d <= far)) far = d;
    }
    *moved = far;
    if (!(far <= set[MC_S_JUMP])) return MC_LEG_JUMP;
    if (!certify) {
        mc_dense(s.o.kkt.sparsity_out(0), s.hnz, out[5]);
        mc_dense(s.o.kkt.sparsity_out(1), s.jnz, out[6]);
        mc_dense(s.o.kkt.sparsity_out(2), gknz, out[7]);
    }
    for (int k = 0; k < na; ++k) rows[k] = idx[k];
    *n_rows = na;
    return MC_LEG_DONE;
}

/* ---- Newton's method from a given start (magchain.solve.chord.ChordKernel.newton) ----------
 *
 * NewtonSolver._newton_on on one active set as one call: the chord iteration from (x, lam) on
 * the rows idx with the factorization lu, piv (1-based) of the chord's KKT matrix, the checks
 * of the active set, and at the solution the KKT function (for the caller's second-order test
 * and the next step) and the shape.
 *
 * Returns MC_CONVERGED (0): x and lam the solution, out[0..4] the outputs of shape there and
 * out[5..7] the Hessian, Jacobian and g of the KKT function, dense column-major; one of the
 * chord iteration's statuses (1-4) when it gave up, MC_BAD_CALL (5), or MC_NEWTON_OPENS /
 * MC_NEWTON_VIOLATED with x, lam and g_end (the residual's g) where the iteration converged.
 * The settings are those of magchain_leg (the tolerances and MC_S_MULT, MC_S_FEAS_TOL). */
MC_EXPORT int magchain_newton(void *const *pointers, int nx, int ng, int n_eq, int na,
                              const int *idx, double *x, double *lam, const double *p,
                              const double *lbg, double *lu, int *piv, const double *set,
                              int max_iter, int *iterations, double *g_end, double *const *out,
                              double *wr, mc_int *wi, void **wp) {
    mc_state s;
    *iterations = 0;
    if (nx <= 0 || ng < 0 || n_eq < 0 || n_eq > ng || na < 0 || na > ng || na > nx ||
        max_iter < 0)
        return MC_BAD_CALL;
    mc_leg_layout L = mc_leg_setup(&s, pointers, nx, ng, wr, wi, wp);
    s.na = na;
    s.n = nx + na;
    s.idx = idx;
    s.p = p;
    for (int i = 0; i < ng; ++i) s.pos[i] = -1;
    for (int k = 0; k < na; ++k) {
        if (idx[k] < 0 || idx[k] >= ng) return MC_BAD_CALL;
        s.pos[idx[k]] = k;
    }
    double *gknz = wr + L.gknz, *shnz[MC_SHAPE_OUTPUTS];
    for (int k = 0; k < MC_SHAPE_OUTPUTS; ++k) shnz[k] = wr + L.shnz[k];
    mc_int nv = (mc_int)nx + ng;
    double *v = wr + L.vec;
    double *r = v, *step = v + nv, *grad = v + 2 * nv, *g = v + 3 * nv;

    int status = mc_chord_loop(&s, x, lam, lbg, lu, piv, set[MC_S_TOL], max_iter,
                               set[MC_S_MAX_STEP], set[MC_S_RATIO], grad, g, iterations, r, step);
    if (status != MC_CONVERGED) return status;
    int held = mc_set_holds(&s, lam, g, lbg, n_eq, set);
    if (held) {
        memcpy(g_end, g, (size_t)ng * sizeof(double));
        return held;
    }
    if (mc_kkt(&s, x, lam, gknz)) return MC_BAD_CALL;
    if (mc_shape(&s, x, shnz)) return MC_BAD_CALL;
    for (int k = 0; k < MC_SHAPE_OUTPUTS; ++k)
        mc_dense(s.o.shape.sparsity_out(k), shnz[k], out[k]);
    mc_dense(s.o.kkt.sparsity_out(0), s.hnz, out[5]);
    mc_dense(s.o.kkt.sparsity_out(1), s.jnz, out[6]);
    mc_dense(s.o.kkt.sparsity_out(2), gknz, out[7]);
    return MC_CONVERGED;
}
