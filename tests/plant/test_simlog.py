"""The simulated log's type and status codes (``jaxmon._src.plant.simlog``)."""

import jax.numpy as jnp
import numpy as np

from jaxmon._src.plant import simlog


def test_status_codes_and_names():
    assert simlog.STATUS_NAMES[simlog.STATUS_OK] == "ok"
    assert simlog.STATUS_NAMES[simlog.STATUS_DIVERGED] == "diverged"
    assert simlog.STATUS_NAMES[simlog.STATUS_INVALID] == "invalid"


def test_monitor_input_reads_the_log_fields():
    T, n = 5, 7
    z = jnp.zeros((T, n))
    lg = simlog.Log(
        t=jnp.arange(T) * 1e-3, q=z + 1, qd=z + 2, theta=z, tau_J=z, dtau_J=z, r=z + 3,
        q_d=z, qd_d=z + 4, contact_force=jnp.zeros((T, 4)), tau_cmd=z,
        saturated=z.astype(bool), detected=jnp.zeros(T, bool), post=jnp.zeros(T, bool),
        phase=jnp.zeros(T, jnp.int32), t_d=jnp.asarray(0.002), q_d_impact=jnp.ones(n) * 5,
        r_b=jnp.ones(n), status=jnp.asarray(0), plan=None,
    )
    mi = lg.monitor_input()
    np.testing.assert_array_equal(np.asarray(mi.r), 3.0)
    np.testing.assert_array_equal(np.asarray(mi.qd_d), 4.0)
    np.testing.assert_array_equal(np.asarray(mi.q_d), 5.0)
    assert float(mi.t_d) == 0.002


def test_sensor_noise_and_run_status():
    import jaxmon as jm

    sc = jm.Scenario(seed=3, noise_q=1e-3, noise_qd=0.0, noise_tau=0.5)
    nz, stds = simlog.sensor_noise(sc, 200, 7, jnp.float64, True)
    assert nz.shape == (200, 4, 7)
    np.testing.assert_allclose(np.asarray(stds), [1e-3, 0.0, 1e-3, 0.5])
    np.testing.assert_array_equal(np.asarray(nz[:, 1]), 0.0)  # qd: no noise asked
    assert 0.7e-3 < float(jnp.std(nz[:, 0])) < 1.3e-3
    off, _ = simlog.sensor_noise(sc, 200, 7, jnp.float64, False)
    assert not np.any(np.asarray(off))
    params = jm.default_params()
    q = jnp.zeros((5, 3))
    def status(s, refs=True, surface=True, qd_max=1.0, q=q):
        return int(simlog.run_status(s, params, jnp.float64, jnp.asarray(refs),
                                     jnp.asarray(surface), q, q, jnp.asarray(qd_max)))

    assert status(jm.Scenario()) == simlog.STATUS_OK
    assert status(jm.Scenario(alpha_deg=0.0)) == simlog.STATUS_INVALID
    assert status(jm.Scenario(beta_deg=61.0)) == simlog.STATUS_INVALID
    assert status(jm.Scenario(noise_q=-1.0)) == simlog.STATUS_INVALID
    assert status(jm.Scenario(), refs=False) == simlog.STATUS_INVALID
    assert status(jm.Scenario(), surface=False) == simlog.STATUS_INVALID
    assert status(jm.Scenario(), qd_max=60.0) == simlog.STATUS_DIVERGED
    assert status(jm.Scenario(), q=q.at[2, 1].set(jnp.nan)) == simlog.STATUS_DIVERGED
