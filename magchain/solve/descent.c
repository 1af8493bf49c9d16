/* The projected Newton descent of a cold solve, compiled (magchain.solve.descent).
 *
 * magchain.solve.descent.descend step for step: the projection onto the equalities by
 * Gauss-Newton steps, the least-squares multipliers, the regularized Newton step along the
 * tangent space (one Cholesky factorization of H + delta I + rho A'A), the backtracking line
 * search on the energy. It calls the model's compiled constraints, objective and kkt functions
 * through the pointers of their library, LAPACK's dposv, dpotrf and dpotrs through SciPy's, and
 * every matrix product through NumPy's own BLAS with the arguments numpy.matmul passes for the
 * Python descent's arrays (A row-major, the solutions of dpotrs column-major): its iterates are
 * the Python descent's bit for bit. magchain.solve.descent_kernel checks that on a model's first
 * solve, and runs the Python descent wherever they would differ.
 */
#include <math.h>
#include <string.h>

#include "casadi_call.h"
#include "linalg.h"

/* pointers: constraints, objective, kkt (five each: eval, work, sparsity_out, checkout,
 * release), then dposv, dpotrf, dpotrs, then NumPy's cblas_ddot, cblas_dgemv, cblas_dgemm,
 * cblas_dsyrk */
enum { MC_DESCENT_POINTERS = 22 };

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
    mc_blas blas; /* NumPy's */
    int nx, ng, ne;
    const double *p, *lbg;
    const double **arg;
    double **res;
    mc_int *iw;
    double *w;
    double *gnz, *anz, *fnz, *gfnz, *hnz; /* outputs' nonzeros */
    double *an, *am;                      /* products' vectors of n and of m */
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
    mc_blas_load(p + 18, &s->blas);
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
    /* as magchain_descend lays them out: six vectors of n (trial, dx, gf, gf_t, grad_l, a
     * product), g, three vectors of m (c, mu, a product), lam_full, the slacks, A and the
     * trial's A, A A' and A W (row-major and column-major), H, M and its factor, the
     * right-hand sides */
    z.n_real = z.n_w + z.nz + 6 * n + (mc_int)ng + 3 * m + (mc_int)ng + (mc_int)ng + 2 * m * n +
               3 * m * m + 3 * n * n + n * (1 + m);
    z.n_int = z.n_iw;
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

/* The products of the Python descent as numpy.matmul computes them on its arrays (A (m, n)
 * row-major, m and n at least 2: matmul has loops of its own where a dimension is 1): the BLAS
 * call and arguments it takes for these shapes and layouts. */

/* A @ v (v of n) into out (m) */
static void np_av(const mc_dstate *s, const double *a, int m, int n, const double *v,
                  double *out) {
    s->blas.gemv(MC_COL_MAJOR, MC_TRANS, n, m, 1.0, a, n, v, 1, 0.0, out, 1);
}

/* The lower triangle of a row-major (n, n) from its upper one, as matmul fills it after syrk */
static void np_mirror(double *out, int n) {
    for (int i = 0; i < n; ++i)
        for (int j = i + 1; j < n; ++j) out[(size_t)j * n + i] = out[(size_t)i * n + j];
}

/* A @ A.T into out (m, m) row-major */
static void np_aat(const mc_dstate *s, const double *a, int m, int n, double *out) {
    memset(out, 0, (size_t)m * m * sizeof(double));
    s->blas.syrk(MC_ROW_MAJOR, MC_UPPER, MC_NO_TRANS, m, n, 1.0, a, n, 0.0, out, m);
    np_mirror(out, m);
}

/* A.T @ A into out (n, n) row-major */
static void np_ata(const mc_dstate *s, const double *a, int m, int n, double *out) {
    memset(out, 0, (size_t)n * n * sizeof(double));
    s->blas.syrk(MC_ROW_MAJOR, MC_UPPER, MC_TRANS, n, m, 1.0, a, n, 0.0, out, n);
    np_mirror(out, n);
}

/* A @ W into out (m, m) row-major, W (n, m) column-major */
static void np_aw(const mc_dstate *s, const double *a, int m, int n, const double *w,
                  double *out) {
    memset(out, 0, (size_t)m * m * sizeof(double));
    s->blas.gemm(MC_ROW_MAJOR, MC_NO_TRANS, MC_TRANS, m, m, n, 1.0, a, n, w, n, 0.0, out, m);
}

/* constraints at x: c = g - lbg of the equalities (ne), their Jacobian A (ne, nx) dense
 * row-major, the slacks g - lbg of the inequalities (ng - ne) */
static int mc_dcon(mc_dstate *s, const double *x, double *c, double *a, double *slack,
                   double *g) {
    s->arg[0] = x;
    s->arg[1] = s->p;
    s->res[0] = s->gnz;
    s->res[1] = s->anz;
    if (mc_dcall(&s->con, s)) return 1;
    mc_dense(s->con.sparsity_out(0), s->gnz, g); /* (ng, 1) */
    for (int i = 0; i < s->ne; ++i) c[i] = g[i] - s->lbg[i];
    for (int i = s->ne; i < s->ng; ++i) slack[i - s->ne] = g[i] - s->lbg[i];
    mc_dense_rows(s->con.sparsity_out(1), s->anz, a);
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

/* descent._project: x moved onto c = 0 in place; 0 when within tol, 1 when not, 2 when a
 * function fails */
static int mc_project(mc_dstate *s, double *x, double *c, double *a, double *slack, double *g,
                      double *aat, const double *set) {
    int m = s->ne, n = s->nx, one = 1, info = 0;
    char up = 'U';
    int pmax = (int)set[MC_D_PROJ_MAX];
    double *y = s->am;
    for (int it = 0; it < pmax; ++it) {
        if (mc_dcon(s, x, c, a, slack, g)) return 2;
        double viol = 0.0;
        int finite = 1;
        for (int i = 0; i < m; ++i) {
            double v = fabs(c[i]);
            if (!isfinite(v)) finite = 0;
            if (v > viol) viol = v;
        }
        if (finite && viol <= set[MC_D_PROJ_TOL]) return 0;
        if (!finite) return 1;
        np_aat(s, a, m, n, aat);
        memcpy(y, c, (size_t)m * sizeof(double));
        s->posv(&up, &m, &one, aat, &m, y, &m, &info);
        if (info != 0) return 1;
        np_btv(&s->blas, a, m, n, y, s->an); /* x - A' y */
        for (int k = 0; k < n; ++k) x[k] = x[k] - s->an[k];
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
    if (nx < 2 || ne < 2 || ne > ng || max_iter < 0) return MC_D_BAD_CALL;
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
    s.an = q + 5 * n;
    q += 6 * n;
    double *gbuf = q;
    q += ng;
    double *c = q, *mu = q + m;
    s.am = q + 2 * m;
    q += 3 * m;
    double *lam_full = q;
    q += ng;
    double *slack = q;
    q += ng;
    double *a = q, *a_t = q + (size_t)m * n;
    q += 2 * (size_t)m * n;
    double *aat = q, *aw = q + (size_t)m * m, *awc = q + 2 * (size_t)m * m;
    q += 3 * (size_t)m * m;
    double *h = q, *mm = q + (size_t)n * n, *chol = q + 2 * (size_t)n * n;
    q += 3 * (size_t)n * n;
    double *rhs = q;
    char up = 'U';
    int one = 1, info = 0;

    int pr = mc_project(&s, x, c, a, slack, gbuf, aat, set);
    if (pr == 2) return MC_D_BAD_CALL;
    if (pr) return MC_D_INFEASIBLE_START;
    double f;
    if (mc_dobj(&s, x, &f, gf)) return MC_D_BAD_CALL;
    double delta = 0.0;
    for (int it = 0; it <= max_iter; ++it) {
        *iterations = it;
        *f_out = f;
        /* _multipliers: lam = -(A A')^-1 A gf, and the smallest squared row norm of A */
        np_aat(&s, a, m, n, aat);
        double row_sq = aat[0];
        for (int i = 1; i < m; ++i) row_sq = np_min(row_sq, aat[(size_t)i * m + i]);
        np_av(&s, a, m, n, gf, lam);
        s.posv(&up, &m, &one, aat, &m, lam, &m, &info);
        for (int i = 0; i < m; ++i) lam[i] = info == 0 ? -lam[i] : NAN;
        /* grad_l = gf + A' lam */
        double res = 0.0;
        int finite = 1;
        np_btv(&s.blas, a, m, n, lam, s.an);
        for (int k = 0; k < n; ++k) grad_l[k] = gf[k] + s.an[k];
        for (int k = 0; k < n; ++k) {
            double v = grad_l[k];
            if (!isfinite(v)) finite = 0;
            if (fabs(v) > res) res = fabs(v);
        }
        if (!finite) return MC_D_NON_FINITE_GRADIENT;
        if (res <= set[MC_D_TOL]) return MC_D_CONVERGED;
        if (it == max_iter) break;
        /* the Hessian of f + lam'c, symmetrized */
        for (int i = 0; i < ng; ++i) lam_full[i] = i < m ? lam[i] : 0.0;
        static const double unit = 1.0;
        s.arg[0] = x;
        s.arg[1] = p;
        s.arg[2] = &unit;
        s.arg[3] = lam_full;
        s.res[0] = s.hnz;
        for (int k = 1; k < 3; ++k) s.res[k] = 0; /* the Hessian alone */
        if (mc_dcall(&s.kkt, &s)) return MC_D_BAD_CALL;
        mc_dense(s.kkt.sparsity_out(0), s.hnz, h);
        mc_symmetrize(h, n);
        /* _tangent_step: M = H + rho A'A, the smallest delta making M + delta I definite */
        if (!(row_sq > 0.0)) return MC_D_NOT_REGULARIZED;
        double scale = mc_hessian_scale(h, n);
        double rho = set[MC_D_PENALTY] * scale / row_sq;
        np_ata(&s, a, m, n, chol);
        for (size_t k = 0; k < (size_t)n * n; ++k) mm[k] = h[k] + rho * chol[k];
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
        /* the right-hand sides [-grad_l, A'] column-major */
        int nr = 1 + m;
        for (int k = 0; k < n; ++k) rhs[k] = -grad_l[k];
        for (int i = 0; i < m; ++i)
            memcpy(rhs + (size_t)(1 + i) * n, a + (size_t)i * n, (size_t)n * sizeof(double));
        s.potrs(&up, &n, &nr, chol, &n, rhs, &n, &info);
        if (info != 0) return MC_D_NOT_REGULARIZED;
        /* (A W) mu = A y, then dx = y - W mu */
        const double *yv = rhs, *w = rhs + n;
        np_aw(&s, a, m, n, w, aw);
        for (int i = 0; i < m; ++i) /* column-major, as SciPy's wrapper copies it */
            for (int j = 0; j < m; ++j) awc[i + (size_t)j * m] = aw[(size_t)i * m + j];
        np_av(&s, a, m, n, yv, mu);
        s.posv(&up, &m, &one, awc, &m, mu, &m, &info);
        if (info != 0) return MC_D_NOT_REGULARIZED;
        np_btv(&s.blas, w, m, n, mu, s.an);
        for (int k = 0; k < n; ++k) dx[k] = yv[k] - s.an[k];
        double longest = 0.0;
        for (int k = 0; k < n; ++k) {
            if (!isfinite(dx[k])) return MC_D_NON_FINITE_STEP;
            if (fabs(dx[k]) > longest) longest = fabs(dx[k]);
        }
        if (longest > set[MC_D_MAX_STEP]) {
            double cut = set[MC_D_MAX_STEP] / longest;
            for (int k = 0; k < n; ++k) dx[k] *= cut;
        }
        double slope = np_dot(&s.blas, n, grad_l, dx);
        if (slope > 0.0) slope = 0.0;
        /* the line search */
        double alpha = 1.0;
        int accepted = 0, ls_max = (int)set[MC_D_LS_MAX];
        for (int t = 0; t < ls_max; ++t) {
            for (int k = 0; k < n; ++k) trial[k] = x[k] + alpha * dx[k];
            /* the trial's projection: its A replaces a only when accepted, so into a_t */
            int tp = mc_project(&s, trial, c, a_t, slack, gbuf, aat, set);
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
