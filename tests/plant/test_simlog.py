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
