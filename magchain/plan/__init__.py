"""Inverse planning: the external magnet pose that brings the robot's tip to a target.

The decision variables are the magnet's centre c (m) and its unit dipole direction u; the
magnet's moment magnitude is fixed. Every sphere centre must stay at least ``min_distance`` from c
(where the point-dipole model of the magnet holds) and c may be limited to a box. The objective is

    F(c, u) = |tip − target|² / d²  +  ρ (|c − c₀|² / ℓ² + |u − u₀|²),

the squared tip error in sphere diameters d plus a small pull toward the starting pose (c₀, u₀),
so that among the many poses that put the tip on the target (five pose coordinates for three tip
coordinates) the planner returns one near where the magnet already is; ℓ is a pose length
(default: the magnet diameter).

Two methods (``PLAN_METHODS``):

``"outer"`` (the default)
    A trust-region Gauss-Newton (Levenberg-Marquardt) iteration over the pose around
    warm-started forward solves. d(tip)/d(pose) and d(centres)/d(pose) come from the implicit
    function theorem on the forward KKT system (:mod:`magchain.solve.sensitivity`). Each step
    solves a five-variable QP (linearized distance constraints, the box, the trust region, a cap
    of ``max_move`` sphere diameters on the predicted sphere moves) and adds half the geodesic
    acceleration (the tip's path curves strongly in the one direction the tip barely moves in:
    toward or away from the base). A step is accepted only when the equilibrium found from the
    previous one, started from its second-order prediction, stays within ``jump_tol`` sphere
    diameters of that prediction, is stable and keeps every constraint: the accepted iterates
    are a continuation path, and the final equilibrium is the one a user gets by moving the
    magnet through them. The damped steps are minimum-norm in the pose directions that leave
    the tip where it is, so the pose found is near the start; ``nearest_iter`` undamped steps
    can move it further toward the minimizer of F. When the iteration stops short of the target (a
    local minimum of the tip error, often on the box), it is restarted along other paths
    (:meth:`Planner.seeds`).
``"kkt"``
    One NLP over the shape and the pose together, with the forward problem's first-order
    conditions (∇ₓL = 0, the equalities, the inequalities active at the starting equilibrium
    held active with signed multipliers, the others kept feasible) as constraints, solved by
    IPOPT (exact Hessian, adaptive barrier, the shape in the reach box, the centre within
    ``POSE_REACH`` pose lengths of the start). When it does not converge, the tip target is
    approached in pieces. The planned equilibrium must pass the second-order test (the NLP
    only knows first-order conditions and often ends on a saddle of the energy); the planned
    pose is then realized by moving the magnet along straight segments (centre linear,
    direction along the great circle) with the same predictor-corrector steps, and the
    realized shape must match the planned one.

Either way, a realized equilibrium that misses the target, is unstable or lies on another branch
than the plan assumed is not ``reached``: the planner repairs it (outer iterations from the
realized state, extending the path) when ``repair`` is on, and reports it otherwise.
"""
