/* The projected Newton descent of a cold solve, compiled (magchain.solve.descent).
 *
 * magchain.solve.descent.descend step for step: the projection onto the equalities by
 * Gauss-Newton steps, the least-squares multipliers, the regularized Newton step along the
 * tangent space (one Cholesky factorization of H + delta I + rho A'A), the backtracking line
 * search on the energy. It calls the model's compiled constraints, objective and kkt functions
 * through the pointers of their library and LAPACK's dposv, dpotrf and dpotrs through SciPy's.
 * Its products are plain loops, not NumPy's BLAS, so its iterates differ from the Python ones at
 * the rounding level: it is an option (SolverOptions.compiled_descent), not the default.
 */
#include <math.h>
#include <string.h>

#include "casadi_call.h"

typedef void (*mc_posv)(char *uplo, int *n, int *nrhs, double *a, int *lda, double *b, int *ldb,
                        int *info);
typedef void (*mc_potrf)(char *uplo, int *n, double *a, int *lda, int *info);
typedef void (*mc_potrs)(char *uplo, int *n, int *nrhs, double *a, int *lda, double *b, int *ldb,
                         int *info);

/* pointers: constraints, objective, kkt (five each: eval, work, sparsity_out, checkout,
 * release), then dposv, dpotrf, dpotrs */
enum { MC_DESCENT_POINTERS = 18 };

enum {
    MC_D_CONVERGED = 0,
    MC_D_INFEASIBLE_START = 1,
    MC_D_NON_FINITE_GRADIENT = 2,
    MC_D_NOT_REGULARIZED = 3,
    MC_D_NON_FINITE_STEP = 4,
    MC_D_INEQUALITY = 5,
    MC_D_LINE_SEARCH = 6,
    MC_D_NO_CONVERGENCE = 7,
    MC_D_BAD_CALL = 8
};

enum { /* settings, in this order */
    MC_D_TOL,
    MC_D_MAX_STEP,
    MC_D_SLACK_TOL,
    MC_D_PROJ_TOL,
    MC_D_PROJ_MAX,
    MC_D_DELTA_MIN,
    MC_D_ARMIJO,
    MC_D_LS_MAX,
    MC_D_PENALTY,
    MC_D_N_SETTINGS
};

typedef struct {
    mc_function con, obj, kkt;
    mc_posv posv;
    mc_potrf potrf;
    mc_potrs potrs;
    int nx, ng, ne;
    const double *p, *lbg;
    const double **arg;
    double **res;
    mc_int *iw;
    double *w;
    double *gnz, *anz, *fnz, *gfnz, *hnz; /* outputs' nonzeros */
} mc_dstate;

static int mc_dcall(const mc_function *f, mc_dstate *s) {
    return mc_evaluate(f, s->arg, s->res, s->iw, s->w);
}

static void mc_dload(void *const *p, mc_dstate *s) {
    mc_function_load(p, &s->con);
    mc_function_load(p + 5, &s->obj);
    mc_function_load(p + 10, &s->kkt);
    s->posv = (mc_posv)p[15];
    s->potrf = (mc_potrf)p[16];
    s->potrs = (mc_potrs)p[17];
}

typedef struct {
    mc_int n_arg, n_res, n_iw, n_w, nz, n_real, n_int, n_ptr;
} mc_dsizes;

static mc_dsizes mc_dplan(const mc_dstate *s, int nx, int ng, int ne) {
    const mc_function *fs[3] = {&s->con, &s->obj, &s->kkt};
    mc_sizes w = mc_largest_work(fs, 3);
    mc_dsizes z = {w.n_arg, w.n_res, w.n_iw, w.n_w, 0, 0, 0, 0};
    z.nz = mc_nnz(s->con.sparsity_out(0)) + mc_nnz(s->con.sparsity_out(1)) +
           mc_nnz(s->obj.sparsity_out(0)) + mc_nnz(s->obj.sparsity_out(1)) +
           mc_nnz(s->kkt.sparsity_out(0));
    mc_int n = nx, m = ne;
    /* as magchain_descend lays them out: seven vectors of n (trial, dx, gf, gf_t, grad_l,
     * y, spare), g, c and mu, lam_full, the slacks, A and the trial's A, A A' and A W, H, M
     * and its factor, the right-hand sides */
    z.n_real = z.n_w + z.nz + 7 * n + (mc_int)ng + 2 * m + (mc_int)ng + (mc_int)ng + 2 * m * n +
               2 * m * m + 3 * n * n + n * (1 + m);
    z.n_int = z.n_iw + (mc_int)ne * nx + ne; /* and each row's nonzero columns */
    z.n_ptr = z.n_arg + z.n_res;
    return z;
}

MC_EXPORT int magchain_descent_work(void *const *pointers, int nx, int ng, int ne,
                                    mc_int *n_real, mc_int *n_int, mc_int *n_ptr) {
    mc_dstate s;
    mc_dload(pointers, &s);
    mc_dsizes z = mc_dplan(&s, nx, ng, ne);
    *n_real = z.n_real;
    *n_int = z.n_int;
    *n_ptr = z.n_ptr;
    return 0;
}

/* constraints at x: c = g - lbg of the equalities (ne), their Jacobian A (ne, nx) dense
 * column-major, the slacks g - lbg of the inequalities (ng - ne) */
static int mc_dcon(mc_dstate *s, const double *x, double *c, double *a, double *slack,
                   double *g) {
    s->arg[0] = x;
    s->arg[1] = s->p;
    s->res[0] = s->gnz;
    s->res[1] = s->anz;
    if (mc_dcall(&s->con, s)) return 1;
    const mc_int *gsp = s->con.sparsity_out(0);
    double *gd = g;
    mc_dense(gsp, s->gnz, gd); /* (ng, 1) */
    for (int i = 0; i < s->ne; ++i) c[i] = gd[i] - s->lbg[i];
    for (int i = s->ne; i < s->ng; ++i) slack[i - s->ne] = gd[i] - s->lbg[i];
    mc_dense(s->con.sparsity_out(1), s->anz, a);
    return 0;
}

static int mc_dobj(mc_dstate *s, const double *x, double *f, double *gf) {
    s->arg[0] = x;
    s->arg[1] = s->p;
    s->res[0] = s->fnz;
    s->res[1] = s->gfnz;
    if (mc_dcall(&s->obj, s)) return 1;
    double fv[1];
    mc_dense(s->obj.sparsity_out(0), s->fnz, fv);
    *f = fv[0];
    mc_dense(s->obj.sparsity_out(1), s->gfnz, gf);
    return 0;
}

/* Each row's nonzero columns of A (m, n) column-major: cols[i * n ..], count[i]. */
static void mc_rows(const double *a, int m, int n, int *cols, int *count) {
    for (int i = 0; i < m; ++i) count[i] = 0;
    for (int k = 0; k < n; ++k)
        for (int i = 0; i < m; ++i)
            if (a[i + (size_t)k * m] != 0.0) cols[(size_t)i * n + count[i]++] = k;
}

/* A A' (m, m) column-major of A (m, n) column-major, from its rows' nonzeros */
static void mc_aat(const double *a, int m, int n, const int *cols, const int *count,
                   double *out) {
    for (int i = 0; i < m; ++i)
        for (int j = 0; j <= i; ++j) {
            double v = 0.0;
            const int *ci = cols + (size_t)i * n;
            for (int t = 0; t < count[i]; ++t) {
                int k = ci[t];
                v += a[i + (size_t)k * m] * a[j + (size_t)k * m];
            }
            out[i + (size_t)j * m] = v;
            out[j + (size_t)i * m] = v;
        }
}

/* descent._project: x moved onto c = 0 in place; 0 when within tol, 1 when not */
static int mc_project(mc_dstate *s, double *x, double *c, double *a, double *slack, double *g,
                      double *aat, double *y, int *cols, int *count, const double *set) {
    int m = s->ne, n = s->nx, one = 1, info = 0;
    char up = 'U';
    int pmax = (int)set[MC_D_PROJ_MAX];
    for (int it = 0; it < pmax; ++it) {
        if (mc_dcon(s, x, c, a, slack, g)) return 2;
        if (m == 0) return 0;
        double viol = 0.0;
        int finite = 1;
        for (int i = 0; i < m; ++i) {
            double v = fabs(c[i]);
            if (!isfinite(v)) finite = 0;
            if (v > viol) viol = v;
        }
        if (finite && viol <= set[MC_D_PROJ_TOL]) return 0;
        if (!finite) return 1;
        mc_rows(a, m, n, cols, count);
        mc_aat(a, m, n, cols, count, aat);
        memcpy(y, c, (size_t)m * sizeof(double));
        s->posv(&up, &m, &one, aat, &m, y, &m, &info);
        if (info != 0) return 1;
        for (int i = 0; i < m; ++i) /* x -= A' y, row by row */
            for (int t = 0; t < count[i]; ++t) {
                int k = cols[(size_t)i * n + t];
                x[k] -= a[i + (size_t)k * m] * y[i];
            }
    }
    return 1;
}

/* The descent from x (updated in place); lam (ne) the multipliers at the end, *f the energy,
 * *iterations the Newton steps. Returns one of the MC_D_ statuses. */
MC_EXPORT int magchain_descend(void *const *pointers, int nx, int ng, int ne, double *x,
                               const double *p, const double *lbg, const double *set,
                               int max_iter, double *lam, double *f_out, int *iterations,
                               double *wr, mc_int *wi, void **wp) {
    mc_dstate s;
    *iterations = 0;
    if (nx <= 0 || ne < 0 || ne > ng || max_iter < 0) return MC_D_BAD_CALL;
    mc_dload(pointers, &s);
    mc_dsizes z = mc_dplan(&s, nx, ng, ne);
    s.nx = nx;
    s.ng = ng;
    s.ne = ne;
    s.p = p;
    s.lbg = lbg;
    s.arg = (const double **)wp;
    s.res = (double **)(wp + z.n_arg);
    s.iw = wi;
    s.w = wr;
    double *q = wr + z.n_w;
    s.gnz = q;
    q += mc_nnz(s.con.sparsity_out(0));
    s.anz = q;
    q += mc_nnz(s.con.sparsity_out(1));
    s.fnz = q;
    q += mc_nnz(s.obj.sparsity_out(0));
    s.gfnz = q;
    q += mc_nnz(s.obj.sparsity_out(1));
    s.hnz = q;
    q += mc_nnz(s.kkt.sparsity_out(0));
    int n = nx, m = ne;
    double *trial = q, *dx = q + n, *gf = q + 2 * n, *gf_t = q + 3 * n, *grad_l = q + 4 * n;
    double *y = q + 5 * n, *g = q + 6 * n; /* g: ng <= ... see below */
    q += 7 * n;
    double *gbuf = q;
    q += ng;
    double *c = q, *mu = q + m, *lam_full = q + 2 * m;
    q += 2 * m + ng;
    double *slack = q;
    q += ng;
    double *a = q, *a_t = q + (size_t)m * n;
    q += 2 * (size_t)m * n;
    double *aat = q, *aw = q + (size_t)m * m;
    q += 2 * (size_t)m * m;
    double *h = q, *mm = q + (size_t)n * n, *chol = q + 2 * (size_t)n * n;
    q += 3 * (size_t)n * n;
    double *rhs = q;
    (void)g;
    (void)a_t;
    char up = 'U';
    int one = 1, info = 0;
    int *cols = (int *)(wi + z.n_iw), *count = cols + (size_t)m * n;

    int pr = mc_project(&s, x, c, a, slack, gbuf, aat, y, cols, count, set);
    if (pr == 2) return MC_D_BAD_CALL;
    if (pr) return MC_D_INFEASIBLE_START;
    double f;
    if (mc_dobj(&s, x, &f, gf)) return MC_D_BAD_CALL;
    double delta = 0.0;
    for (int it = 0; it <= max_iter; ++it) {
        *iterations = it;
        *f_out = f;
        /* least-squares multipliers */
        mc_rows(a, m, n, cols, count); /* a: the current point's */
        if (m) {
            mc_aat(a, m, n, cols, count, aat);
            for (int i = 0; i < m; ++i) {
                double v = 0.0;
                for (int t = 0; t < count[i]; ++t) {
                    int k = cols[(size_t)i * n + t];
                    v += a[i + (size_t)k * m] * gf[k];
                }
                lam[i] = v;
            }
            s.posv(&up, &m, &one, aat, &m, lam, &m, &info);
            for (int i = 0; i < m; ++i) lam[i] = info == 0 ? -lam[i] : NAN;
        }
        double res = 0.0;
        int finite = 1;
        memcpy(grad_l, gf, (size_t)n * sizeof(double));
        for (int i = 0; i < m; ++i)
            for (int t = 0; t < count[i]; ++t) {
                int k = cols[(size_t)i * n + t];
                grad_l[k] += a[i + (size_t)k * m] * lam[i];
            }
        for (int k = 0; k < n; ++k) {
            double v = grad_l[k];
            if (!isfinite(v)) finite = 0;
            if (fabs(v) > res) res = fabs(v);
        }
        if (!finite) return MC_D_NON_FINITE_GRADIENT;
        if (res <= set[MC_D_TOL]) return MC_D_CONVERGED;
        if (it == max_iter) break;
        /* the Hessian of f + lam'c */
        for (int i = 0; i < ng; ++i) lam_full[i] = i < m ? lam[i] : 0.0;
        static const double unit = 1.0;
        s.arg[0] = x;
        s.arg[1] = p;
        s.arg[2] = &unit;
        s.arg[3] = lam_full;
        s.res[0] = s.hnz;
        for (int k = 1; k < 4; ++k) s.res[k] = 0;
        if (mc_dcall(&s.kkt, &s)) return MC_D_BAD_CALL;
        mc_dense(s.kkt.sparsity_out(0), s.hnz, h);
        for (int j = 0; j < n; ++j)
            for (int i = j + 1; i < n; ++i) {
                double v = 0.5 * (h[i + (size_t)j * n] + h[j + (size_t)i * n]);
                h[i + (size_t)j * n] = v;
                h[j + (size_t)i * n] = v;
            }
        /* the tangent step: M = H + rho A'A, the smallest delta making M + delta I definite */
        double scale = 1.0, row_sq = m ? INFINITY : 1.0;
        for (int i = 0; i < n; ++i)
            if (fabs(h[i + (size_t)i * n]) > scale) scale = fabs(h[i + (size_t)i * n]);
        for (int i = 0; i < m; ++i) {
            double v = 0.0;
            for (int t = 0; t < count[i]; ++t) {
                int k = cols[(size_t)i * n + t];
                v += a[i + (size_t)k * m] * a[i + (size_t)k * m];
            }
            if (v < row_sq) row_sq = v;
        }
        if (!(row_sq > 0.0)) return MC_D_NOT_REGULARIZED;
        double rho = set[MC_D_PENALTY] * scale / row_sq;
        memcpy(mm, h, (size_t)n * n * sizeof(double)); /* H + rho A'A, row by row */
        for (int i = 0; i < m; ++i) {
            const int *ci = cols + (size_t)i * n;
            for (int t1 = 0; t1 < count[i]; ++t1)
                for (int t2 = 0; t2 < count[i]; ++t2) {
                    int k1 = ci[t1], k2 = ci[t2];
                    mm[k1 + (size_t)k2 * n] +=
                        rho * (a[i + (size_t)k1 * m] * a[i + (size_t)k2 * m]);
                }
        }
        double last = delta, d = 0.0;
        int ok = 0;
        while (d <= 1e8 * scale) {
            memcpy(chol, mm, (size_t)n * n * sizeof(double));
            for (int i = 0; i < n; ++i) chol[i + (size_t)i * n] += d;
            s.potrf(&up, &n, chol, &n, &info);
            if (info == 0) {
                ok = 1;
                break;
            }
            double lo = set[MC_D_DELTA_MIN] * scale, l3 = last / 3.0;
            d = d == 0.0 ? (lo > l3 ? lo : l3) : 8.0 * d;
        }
        if (!ok) return MC_D_NOT_REGULARIZED;
        delta = d;
        int nr = 1 + m;
        for (int k = 0; k < n; ++k) {
            rhs[k] = -grad_l[k];
            for (int i = 0; i < m; ++i) rhs[k + (size_t)(1 + i) * n] = a[i + (size_t)k * m];
        }
        s.potrs(&up, &n, &nr, chol, &n, rhs, &n, &info);
        if (info != 0) return MC_D_NOT_REGULARIZED;
        if (m) {
            /* (A W) mu = A y */
            for (int i = 0; i < m; ++i) {
                const int *ci = cols + (size_t)i * n;
                double v = 0.0;
                for (int t = 0; t < count[i]; ++t) v += a[i + (size_t)ci[t] * m] * rhs[ci[t]];
                mu[i] = v;
                for (int j = 0; j < m; ++j) {
                    double w = 0.0;
                    const double *col = rhs + (size_t)(1 + j) * n;
                    for (int t = 0; t < count[i]; ++t) w += a[i + (size_t)ci[t] * m] * col[ci[t]];
                    aw[i + (size_t)j * m] = w;
                }
            }
            s.posv(&up, &m, &one, aw, &m, mu, &m, &info);
            if (info != 0) return MC_D_NOT_REGULARIZED;
            for (int k = 0; k < n; ++k) {
                double v = rhs[k];
                for (int j = 0; j < m; ++j) v -= rhs[k + (size_t)(1 + j) * n] * mu[j];
                dx[k] = v;
            }
        } else {
            memcpy(dx, rhs, (size_t)n * sizeof(double));
        }
        double longest = 0.0;
        for (int k = 0; k < n; ++k) {
            if (!isfinite(dx[k])) return MC_D_NON_FINITE_STEP;
            if (fabs(dx[k]) > longest) longest = fabs(dx[k]);
        }
        if (longest > set[MC_D_MAX_STEP])
            for (int k = 0; k < n; ++k) dx[k] *= set[MC_D_MAX_STEP] / longest;
        double slope = 0.0;
        for (int k = 0; k < n; ++k) slope += grad_l[k] * dx[k];
        if (slope > 0.0) slope = 0.0;
        /* the line search */
        double alpha = 1.0;
        int accepted = 0, ls_max = (int)set[MC_D_LS_MAX];
        for (int t = 0; t < ls_max; ++t) {
            for (int k = 0; k < n; ++k) trial[k] = x[k] + alpha * dx[k];
            /* the trial's projection: its A replaces a only when accepted, so into a_t */
            int tp = mc_project(&s, trial, c, a_t, slack, gbuf, aat, y, cols, count, set);
            if (tp == 2) return MC_D_BAD_CALL;
            if (tp == 0) {
                double smin = INFINITY;
                for (int i = 0; i < ng - m; ++i)
                    if (slack[i] < smin) smin = slack[i];
                if (ng > m && smin < -set[MC_D_SLACK_TOL]) return MC_D_INEQUALITY;
                double ft;
                if (mc_dobj(&s, trial, &ft, gf_t)) return MC_D_BAD_CALL;
                if (ft <= f + set[MC_D_ARMIJO] * alpha * slope + 1e-14 * fabs(f)) {
                    memcpy(x, trial, (size_t)n * sizeof(double));
                    memcpy(a, a_t, (size_t)m * n * sizeof(double));
                    memcpy(gf, gf_t, (size_t)n * sizeof(double));
                    f = ft;
                    accepted = 1;
                    break;
                }
            }
            alpha *= 0.5;
        }
        if (!accepted) return MC_D_LINE_SEARCH;
    }
    *iterations = max_iter;
    return MC_D_NO_CONVERGENCE;
}
