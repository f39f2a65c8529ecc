"""Gradients over a batch and the classification boundary in beta."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxmon as jm
from jaxmon._src.analysis.sensitivity import SCENARIO_FLOAT_FIELDS, boundary, sensitivity
from jaxmon._src.monitor.classifier import Mode
from jaxmon._src.plant.simulate import closed_loop


@pytest.mark.slow
def test_sensitivity_batch_matches_single():
    tu = jm.tuning("fig7b")
    cfg = jm.SimConfig(checkpoint=True, duration=0.4)
    betas = np.array([-3.0, -1.0, 2.0])
    n = len(betas)
    scen = jm.Scenario(
        alpha_deg=np.full(n, 90.0), x_imp=np.full(n, 0.3), beta_deg=betas,
        seed=np.zeros(n, np.uint32), noise_q=np.zeros(n), noise_qd=np.zeros(n),
        noise_tau=np.zeros(n), z_offset=np.zeros(n), K_scale=np.ones(n),
        k_contact_scale=np.ones(n), gamma_deg=np.zeros(n),
    )
    out = sensitivity(tu, scen, 0.02, cfg, chunk=2)
    assert out.mu.shape == (n,)
    assert set(out.d_scenario) == set(SCENARIO_FLOAT_FIELDS)
    one = jm.margin(tu, jm.Scenario(alpha_deg=90.0, x_imp=0.3, beta_deg=2.0), 0.02, cfg)
    np.testing.assert_allclose(out.mu[2], float(one), rtol=1e-9)  # vmap + grad fuse differently
    assert all(np.all(np.isfinite(v)) for v in out.d_scenario.values())


@pytest.mark.slow
def test_boundary_brackets_the_verdict_flip():
    """The boundary found by Newton / bisection agrees with a fine vmapped beta grid."""
    tu = jm.tuning("fig7b")
    cfg = jm.SimConfig(checkpoint=True)
    b0 = 0.0  # Expected at (90 deg, 0.3 m) under fig7b
    b = boundary(tu, 90.0, 0.3, beta_start=b0, tol=1e-3, config=cfg)
    assert np.isfinite(b.beta_lo) and np.isfinite(b.beta_hi) and b.beta_lo < b0 < b.beta_hi

    def verdicts(betas):
        out = []
        for beta in betas:
            lg = closed_loop(jm.Scenario(alpha_deg=90.0, x_imp=0.3,
                                       beta_deg=jnp.asarray(beta)).as_arrays(), cfg)
            out.append(int(jm.classify(tu, lg).verdict))
        return np.array(out)

    for inner, outer in (b.bracket_lo, b.bracket_hi):
        assert abs(outer - inner) <= 1e-3
        v = verdicts([inner, outer])
        assert v[0] == Mode.Expected and v[1] != Mode.Expected
    # the 1 deg grid walked from the start (what a sweep shows) flips in the same cells
    for br, d in ((b.bracket_lo, -1.0), (b.bracket_hi, 1.0)):
        k = np.ceil((br[1] - b0) * d) - 1  # the walked cell (b0 + d k, b0 + d (k + 1)]
        cells = verdicts([b0 + d * k, b0 + d * (k + 1)])
        assert cells[0] == Mode.Expected and cells[1] != Mode.Expected
