"""The verdict margin: sign of the exact margin == Algorithm 1's verdict, the classifier's own
``margin`` is it, soft -> hard as the temperature goes to 0, gradients against finite
differences and finite through impacts."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon._src.analysis.margin import margin, margin_parts, margins
from jaxmon._src.analysis.sensitivity import margin_and_grad
from jaxmon._src.monitor.classifier import Mode
from jaxmon._src.plant.simulate import closed_loop

TUNINGS = ("fig7a", "fig7b", "fig7c")
CFG = jm.SimConfig(sensor_noise=False)


def _batch(alpha, x_imp, beta):
    A, X, Bt = np.meshgrid(alpha, x_imp, beta, indexing="ij")
    n = A.size
    return jm.Scenario(
        alpha_deg=jnp.asarray(A.ravel(), float), x_imp=jnp.asarray(X.ravel(), float),
        beta_deg=jnp.asarray(Bt.ravel(), float), seed=jnp.zeros(n, jnp.uint32),
        noise_q=jnp.zeros(n), noise_qd=jnp.zeros(n), noise_tau=jnp.zeros(n),
        z_offset=jnp.zeros(n), K_scale=jnp.ones(n), k_contact_scale=jnp.ones(n),
        gamma_deg=jnp.zeros(n),
    )


@pytest.fixture(scope="module")
def small_logs():
    """A small vmapped grid (the paper grid's corners and centre, beta across the boundary)."""
    scen = _batch([60.0, 90.0, 120.0], [0.2, 0.4], [-8.0, -3.0, -1.0, 0.0, 1.0, 3.0])
    return jax.jit(jax.vmap(lambda s: closed_loop(s, CFG)))(scen)


def _verdicts(tu, logs):
    return np.asarray(jax.vmap(lambda lg: jm.classify(tu, lg, max_window=20).verdict)(logs))


@pytest.mark.parametrize("name", TUNINGS)
def test_hard_sign_is_verdict_small_grid(small_logs, name):
    tu = jm.tuning(name)
    mu = np.asarray(margins(tu, small_logs))
    v = _verdicts(tu, small_logs)
    assert np.all(np.asarray(small_logs.status) == 0)
    assert np.all(np.isfinite(mu))
    np.testing.assert_array_equal(mu >= 0, v == Mode.Expected)


def test_soft_tends_to_hard(small_logs):
    tu = jm.tuning("fig7b")
    hard = np.asarray(margins(tu, small_logs))
    soft = jax.jit(lambda T: margins(tu, small_logs, T))  # a traced temperature: smooth path
    errs = [np.max(np.abs(np.asarray(soft(jnp.asarray(T))) - hard))
            for T in (1e-1, 1e-2, 1e-3, 1e-5)]
    assert errs[-1] < 1e-4, errs
    assert errs[1] < errs[0] and errs[3] < errs[2], errs
    # the static-temperature path is the same function
    lg = jax.tree_util.tree_map(lambda x: x[0], small_logs)
    np.testing.assert_allclose(float(margin_parts(tu, lg, 1e-2).mu),
                               float(soft(jnp.asarray(1e-2))[0]), rtol=1e-12, atol=1e-12)


def test_margin_parts_and_thresholds(small_logs):
    """need_e_m is the threshold at which the verdict flips (others fixed), on every decided
    scenario of the small grid whose instantaneous conditions hold."""
    tu = jm.tuning("fig7b")
    flips = 0
    for i in range(int(small_logs.t.shape[0])):
        lg = jax.tree_util.tree_map(lambda x, i=i: x[i], small_logs)
        p = margin_parts(tu, lg)
        if not bool(p.decided) or float(p.inst) < 0:
            continue
        np.testing.assert_allclose(float(p.mu), min(float(p.inst), float(p.post)))
        e = float(p.need_e_m)
        if e <= 0:
            # the envelope holds 0 strictly: Expected for every allowed e_m >= 0 (no flip)
            cases = ((0.0, Mode.Expected),)
        else:
            flips += 1
            cases = ((e * 1.001, Mode.Expected), (e * 0.999, Mode.Unexpected))
        for e_m, want in cases:
            t2 = tu.replace(e_m=e_m)
            assert int(jm.classify(t2, lg).verdict) == want, (i, e_m)
            assert (float(margin_parts(t2, lg).mu) >= 0) == (want == Mode.Expected), (i, e_m)
    assert flips >= 3


@pytest.mark.parametrize("name", TUNINGS + ("per_joint",))
def test_envelope_from_the_classifier_is_the_margins_own(small_logs, name):
    """The exact margin fed the online classifier's envelope (what a sweep does, to skip eq.
    (16)'s scan) equals the margin that computes it, every field bit for bit: the two compute
    the same envelope (eq. 15-16, exact min / max, the same update function)."""
    tu = (jm.tuning("fig7b").replace(e_m=jnp.asarray([0.05, 0.02, 0.04])) if name == "per_joint"
          else jm.tuning(name))

    def both(lg):
        out = jm.classify(tu, lg, max_window=20)
        return (margin_parts(tu, lg, max_window=20),
                margin_parts(tu, lg, max_window=20, envelope=(out.lb, out.ub)), out.margin,
                margin_parts(tu, lg.monitor_input(), max_window=20))

    own, fed, classified, of_input = jax.jit(jax.vmap(both))(small_logs)
    for f in own._fields:
        np.testing.assert_array_equal(np.asarray(getattr(fed, f)), np.asarray(getattr(own, f)),
                                      err_msg=f)
        np.testing.assert_array_equal(np.asarray(getattr(of_input, f)),
                                      np.asarray(getattr(own, f)), err_msg=f)
    # jm.classify's margin is the same verdict margin (it reads its own envelope)
    np.testing.assert_array_equal(np.asarray(classified), np.asarray(own.mu))
    assert len(set(np.sign(np.asarray(own.mu)).tolist())) == 2  # both verdicts occur


def test_envelope_input_is_checked(small_logs):
    tu = jm.tuning("fig7b")
    lg = jax.tree_util.tree_map(lambda x: x[0], small_logs)
    out = jm.classify(tu, lg)
    with pytest.raises(ValueError, match=r"envelope given with temperature = 0\.01"):
        margin_parts(tu, lg, 1e-2, envelope=(out.lb, out.ub))
    with pytest.raises(ValueError, match=r"envelope of shapes \(600, 3\)"):
        margin_parts(tu, lg, envelope=(out.lb[1:], out.ub[1:]))


def test_yet_unknown_and_bad(small_logs):
    tu = jm.tuning("fig7b")
    lg = jax.tree_util.tree_map(lambda x: x[3], small_logs)
    # no detection at all: a huge threshold
    quiet = lg._replace(r_b=lg.r_b * 1e6)
    assert int(jm.classify(tu, quiet).verdict) == Mode.YetUnknown
    mu = float(margin_parts(tu, quiet).mu)
    assert -1.0 <= mu < 0
    # detected, but the log ends before t_j + xi
    k = int(np.argmax(np.asarray(lg.detected)))
    short = jax.tree_util.tree_map(
        lambda x: x[: k + 50] if np.ndim(x) and np.shape(x)[0] == lg.t.shape[0] else x, lg
    )
    assert int(jm.classify(tu, short).verdict) == Mode.YetUnknown
    p = margin_parts(tu, short)
    assert float(p.mu) < 0 and not bool(p.decided)
    # a NaN sample: NaN margin (Algorithm 1 forces Unexpected)
    bad = lg._replace(qd=lg.qd.at[300, 0].set(jnp.nan))
    assert np.isnan(float(margin_parts(tu, bad).mu))
    diverged = lg._replace(status=jnp.asarray(1))
    assert np.isnan(float(margin_parts(tu, diverged).mu))
    assert np.isnan(float(jm.classify(tu, diverged).margin))
    with pytest.raises(ValueError, match="temperature"):
        margin_parts(tu, lg, -1.0)


@pytest.mark.slow  # a reverse pass and 2 x 3 closed loops (~35 s); .ci/run
def test_grad_matches_finite_differences():
    """d mu / d beta, alpha, x_imp, K_scale and the tuning's e_m, a: reverse mode vs central FD."""
    tu = jm.tuning("fig7b")
    cfg = jm.SimConfig(checkpoint=True, duration=0.4)
    sc = jm.Scenario(alpha_deg=90.0, x_imp=0.3, beta_deg=-1.0).as_arrays()
    T = 0.02
    g = margin_and_grad(tu, sc, T, cfg)
    f = jax.jit(lambda s, t: margin(t, s, T, cfg, max_window=15))
    # the simulation fused with the margin in one jit must not flip the grid's ties
    # (t_k - t_j == xi, eq. 18): the same exact margin as on the separately computed log, up to
    # round-off (the traced params let XLA fuse the two programs differently: ~1e-12)
    hard = jax.jit(lambda s: margin(tu, s, 0.0, cfg))(sc)
    sep = margin_parts(tu, closed_loop(sc, cfg))
    np.testing.assert_allclose(float(hard), float(sep.mu), rtol=1e-9)
    parts = jax.jit(lambda s: margin_parts(tu, closed_loop(s, cfg)))(sc)
    assert int(parts.k_decide) == int(sep.k_decide) and bool(parts.decided) == bool(sep.decided)
    for field, h in (("beta_deg", 1e-5), ("alpha_deg", 1e-5), ("x_imp", 1e-5), ("K_scale", 1e-7)):
        v = getattr(sc, field)  # perturbed as f64 arrays: the same jit signature, no retrace
        fd = (f(sc.replace(**{field: v + h}), tu) - f(sc.replace(**{field: v - h}), tu)) / (2 * h)
        np.testing.assert_allclose(float(g.d_scenario[field]), float(fd), rtol=2e-4, atol=1e-6,
                                   err_msg=field)
    tu = jm.Tuning(**{k: jnp.asarray(v) for k, v in tu.as_dict().items()})
    for field, h in (("e_m", 1e-7), ("a", 1e-5)):
        v = getattr(tu, field)
        fd = (f(sc, tu.replace(**{field: v + h})) - f(sc, tu.replace(**{field: v - h}))) / (2 * h)
        np.testing.assert_allclose(float(g.d_tuning[field]), float(fd), rtol=2e-4, atol=1e-6,
                                   err_msg=field)
    assert all(np.isfinite(float(x)) for x in (*g.d_scenario.values(), *g.d_tuning.values()))
    assert float(g.d_tuning["xi"]) == 0.0


@pytest.mark.slow
def test_check_grads_fwd_rev():
    """jax.test_util.check_grads, forward and reverse, order 1, at several scenarios, including
    one whose detection (t_j) lies right after first contact, and the exact margin."""
    from jax.test_util import check_grads

    tu = jm.tuning("fig7b")
    cfg = jm.SimConfig(checkpoint=True, duration=0.4)
    for beta, T in ((-1.0, 0.02), (-4.0, 0.05), (0.5, 0.02), (-1.0, 0.0)):
        sc = jm.Scenario(alpha_deg=80.0, x_imp=0.25, beta_deg=beta).as_arrays()

        def f(b, tz, sc=sc, T=T):
            return margin(tu.replace(zeta=tz), sc.replace(beta_deg=b), T, cfg, max_window=15)

        check_grads(f, (sc.beta_deg, jnp.asarray(0.1)), order=1, modes=("fwd", "rev"),
                    eps=1e-6, atol=1e-4, rtol=1e-4)


@pytest.mark.slow
def test_jacfwd_and_grad_finite_through_impact():
    """Forward-mode Jacobian over the float fields equals reverse mode; gradients of the smooth
    margin stay finite across the impact (z_offset moves the contact)."""
    tu = jm.tuning("fig7b")
    cfg = jm.SimConfig(checkpoint=True, duration=0.4)
    sc = jm.Scenario(alpha_deg=90.0, x_imp=0.3, beta_deg=-2.0).as_arrays()
    fields = ("alpha_deg", "x_imp", "beta_deg", "z_offset", "K_scale", "k_contact_scale")

    def f(v):
        s = sc.replace(**{k: v[i] for i, k in enumerate(fields)})
        return margin(tu, s, 0.02, cfg, max_window=15)

    v0 = jnp.asarray([float(getattr(sc, k)) for k in fields])
    jf = jax.jacfwd(f)(v0)
    jr = jax.grad(f)(v0)
    np.testing.assert_allclose(np.asarray(jf), np.asarray(jr), rtol=1e-8, atol=1e-10)
    gz = jax.vmap(jax.grad(lambda z: margin(tu, sc.replace(z_offset=z), 0.02, cfg, max_window=15)))
    out = np.asarray(gz(jnp.linspace(-0.004, 0.004, 5)))
    assert np.all(np.isfinite(out)), out


@pytest.mark.slow
def test_hard_sign_is_verdict_paper_grid():
    """Every scenario of the paper grid (7161), each of the three Tab. 1 tunings."""
    grid = jm.get_grid("paper")
    scen_all = _batch(grid.alpha_deg, grid.x_imp, grid.beta_deg)
    n = int(scen_all.alpha_deg.shape[0])
    tus = [jm.tuning(k) for k in TUNINGS]

    @jax.jit
    def chunk(s):
        def one(sc):
            lg = closed_loop(sc, CFG)
            v = jnp.stack([jm.classify(t, lg, max_window=20).verdict for t in tus])
            m = jnp.stack([margin_parts(t, lg, max_window=20).mu for t in tus])
            return v, m, lg.status

        return jax.vmap(one)(s)

    C = 256
    bad = 0
    for start in range(0, n, C):
        idx = np.minimum(np.arange(start, start + C), n - 1)
        v, m, st = chunk(jax.tree_util.tree_map(lambda x: x[idx], scen_all))  # noqa: B023
        k = min(C, n - start)
        v, m, st = np.asarray(v)[:k], np.asarray(m)[:k], np.asarray(st)[:k]
        ok = st == 0
        bad += int(np.sum((m[ok] >= 0) != (v[ok] == Mode.Expected)))
        assert np.all(np.isnan(m[~ok]))
    assert bad == 0
