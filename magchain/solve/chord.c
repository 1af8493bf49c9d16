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

#if defined(_WIN32)
#define MC_EXPORT __declspec(dllexport)
#else
#define MC_EXPORT __attribute__((visibility("default")))
#endif

typedef long long int mc_int; /* casadi_int of the generated code */
typedef int (*mc_eval)(const double **arg, double **res, mc_int *iw, double *w, int mem);
typedef int (*mc_work)(mc_int *sz_arg, mc_int *sz_res, mc_int *sz_iw, mc_int *sz_w);
typedef const mc_int *(*mc_sparsity)(mc_int i);
typedef int (*mc_checkout)(void);
typedef void (*mc_release)(int mem);
typedef void (*mc_getrf)(int *m, int *n, double *a, int *lda, int *ipiv, int *info);
typedef void (*mc_getrs)(char *trans, int *n, int *nrhs, double *a, int *lda, int *ipiv,
                         double *b, int *ldb, int *info);

/* pointers, in this order: kkt's eval, work, sparsity_out, checkout, release; the same of
 * residual; dgetrf; dgetrs */
enum { MC_POINTERS = 12 };

enum {
    MC_CONVERGED = 0,
    MC_NON_FINITE = 1,
    MC_NO_CONVERGENCE = 2,
    MC_SINGULAR = 3,
    MC_TOO_LONG = 4,
    MC_BAD_CALL = 5 /* arguments out of range, or a function that failed to evaluate */
};

typedef struct {
    mc_eval eval;
    mc_work work;
    mc_sparsity sparsity_out;
    mc_checkout checkout;
    mc_release release;
} mc_function;

typedef struct {
    mc_function kkt, residual;
    mc_getrf getrf;
    mc_getrs getrs;
} mc_ops;

static void mc_load(void *const *p, mc_ops *o) {
    o->kkt.eval = (mc_eval)p[0];
    o->kkt.work = (mc_work)p[1];
    o->kkt.sparsity_out = (mc_sparsity)p[2];
    o->kkt.checkout = (mc_checkout)p[3];
    o->kkt.release = (mc_release)p[4];
    o->residual.eval = (mc_eval)p[5];
    o->residual.work = (mc_work)p[6];
    o->residual.sparsity_out = (mc_sparsity)p[7];
    o->residual.checkout = (mc_checkout)p[8];
    o->residual.release = (mc_release)p[9];
    o->getrf = (mc_getrf)p[10];
    o->getrs = (mc_getrs)p[11];
}

static mc_int mc_nnz(const mc_int *sp) {
    if (sp[2] == 1) return sp[0] * sp[1]; /* dense */
    return sp[2 + sp[1]];
}

static mc_int mc_max(mc_int a, mc_int b) { return a > b ? a : b; }

/* Work space of the functions: pointers (args and results), integers and reals. */
typedef struct {
    mc_int n_arg, n_res, n_iw, n_w;
} mc_sizes;

static mc_sizes mc_function_sizes(const mc_ops *o) {
    mc_int a1, r1, i1, w1, a2, r2, i2, w2;
    o->kkt.work(&a1, &r1, &i1, &w1);
    o->residual.work(&a2, &r2, &i2, &w2);
    mc_sizes s = {mc_max(a1, a2), mc_max(r1, r2), mc_max(i1, i2), mc_max(w1, w2)};
    return s;
}

/* The work arrays magchain_chord needs for a model of nx variables and ng constraints: reals,
 * integers (casadi_int) and pointers. */
MC_EXPORT int magchain_chord_work(void *const *pointers, int nx, int ng, mc_int *n_real,
                                  mc_int *n_int, mc_int *n_ptr) {
    mc_ops o;
    mc_load(pointers, &o);
    mc_sizes s = mc_function_sizes(&o);
    mc_int n = (mc_int)nx + ng;
    mc_int nz = mc_nnz(o.kkt.sparsity_out(0)) + mc_nnz(o.kkt.sparsity_out(1)) +
                mc_nnz(o.residual.sparsity_out(0)) + mc_nnz(o.residual.sparsity_out(1));
    *n_real = s.n_w + nz + 4 * n; /* CasADi's w, nonzeros, four vectors */
    *n_int = s.n_iw + ng + n; /* CasADi's iw, active positions, pivots */
    *n_ptr = s.n_arg + s.n_res;
    return 0;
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

/* dense[i] of a vector output from its nonzeros */
static void mc_scatter_vector(const mc_int *sp, const double *nz, double *dense) {
    if (sp[2] == 1) {
        memcpy(dense, nz, (size_t)(sp[0] * sp[1]) * sizeof(double));
        return;
    }
    memset(dense, 0, (size_t)sp[0] * sizeof(double));
    const mc_int *colind = sp + 2, *row = sp + 3 + sp[1];
    for (mc_int k = colind[0]; k < colind[1]; ++k) dense[row[k]] = nz[k];
}

static int mc_call(const mc_function *f, mc_state *s) {
    int mem = f->checkout();
    int flag = f->eval(s->arg, s->res, s->iw, s->w, mem);
    f->release(mem);
    return flag;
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
    mc_scatter_vector(s->o.residual.sparsity_out(0), s->gradnz, grad);
    mc_scatter_vector(s->o.residual.sparsity_out(1), s->gnz, g);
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

/* The KKT matrix of the active rows at (x, p, lam), LU-factorized into lu, piv (1-based);
 * 1 when it is singular, 2 when the KKT function fails to evaluate, else 0. */
static int mc_fresh_factor(mc_state *s, const double *x, const double *lam, double *lu,
                           int *piv) {
    static const double one = 1.0;
    s->arg[0] = x;
    s->arg[1] = s->p;
    s->arg[2] = &one;
    s->arg[3] = lam;
    s->res[0] = s->hnz;
    s->res[1] = s->jnz;
    s->res[2] = 0;
    s->res[3] = 0;
    if (mc_call(&s->o.kkt, s)) return 2;
    int n = s->n, nx = s->nx, info = 0;
    memset(lu, 0, (size_t)n * n * sizeof(double));
    mc_scatter_matrix(s->o.kkt.sparsity_out(0), s->hnz, lu, n, 0, 0, 0);
    mc_scatter_matrix(s->o.kkt.sparsity_out(1), s->jnz, lu, n, s->pos, nx, 1);
    s->o.getrf(&n, &n, lu, &n, piv, &info);
    return info != 0 || mc_singular(lu, n);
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

/* The state of a call: the functions, the sizes, the work arrays laid out (CasADi's, the
 * outputs' nonzeros, then *vectors: four of nx + ng), the active rows' positions; nonzero when
 * the sizes or rows are out of range. */
static int mc_setup(mc_state *s, void *const *pointers, int nx, int ng, int na, const int *idx,
                    const double *p, double *wr, mc_int *wi, void **wp, double **vectors) {
    mc_load(pointers, &s->o);
    mc_sizes sz = mc_function_sizes(&s->o);
    s->nx = nx;
    s->ng = ng;
    s->na = na;
    s->n = nx + na;
    s->idx = idx;
    s->p = p;
    s->arg = (const double **)wp;
    s->res = (double **)(wp + sz.n_arg);
    s->iw = wi;
    s->w = wr;
    s->hnz = wr + sz.n_w;
    s->jnz = s->hnz + mc_nnz(s->o.kkt.sparsity_out(0));
    s->gradnz = s->jnz + mc_nnz(s->o.kkt.sparsity_out(1));
    s->gnz = s->gradnz + mc_nnz(s->o.residual.sparsity_out(0));
    *vectors = s->gnz + mc_nnz(s->o.residual.sparsity_out(1));
    s->pos = (int *)(wi + sz.n_iw); /* after CasADi's iw */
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
    double *r, *step;
    *iterations = 0;
    if (mc_setup(&s, pointers, nx, ng, na, idx, p, wr, wi, wp, &r)) return MC_BAD_CALL;
    step = r + (nx + ng);
    int n = s.n, one = 1, info = 0;
    char trans = 'N';
    double last = INFINITY;
    for (int it = 0; it <= max_iter; ++it) {
        *iterations = it;
        if (mc_residual(&s, x, lam, grad, g)) return MC_BAD_CALL;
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
            int f = mc_fresh_factor(&s, x, lam, lu, piv);
            if (f) return f == 2 ? MC_BAD_CALL : MC_SINGULAR;
        }
        last = res;
        for (int i = 0; i < n; ++i) step[i] = -r[i];
        s.o.getrs(&trans, &n, &one, lu, &n, piv, step, &n, &info);
        if (!fresh && !mc_short(step, n, nx, max_step)) {
            /* too long a chord step (its matrix is that of another point): a true one */
            int f = mc_fresh_factor(&s, x, lam, lu, piv);
            if (f) return f == 2 ? MC_BAD_CALL : MC_SINGULAR;
            for (int i = 0; i < n; ++i) step[i] = -r[i];
            s.o.getrs(&trans, &n, &one, lu, &n, piv, step, &n, &info);
        }
        if (!mc_short(step, n, nx, max_step)) return MC_TOO_LONG;
        for (int i = 0; i < nx; ++i) x[i] += step[i];
        for (int k = 0; k < na; ++k) lam[idx[k]] += step[nx + k];
    }
    return MC_NO_CONVERGENCE; /* not reached */
}
