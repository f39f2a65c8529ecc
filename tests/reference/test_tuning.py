"""jaxmon.reference.tuning: the paper's tables by name, duck-typed tunings (a namespace, a dict,
``jaxmon``'s own Tuning), TOML files, per-joint e_m and the errors."""

from __future__ import annotations

import types

import numpy as np
import pytest

import jaxmon.reference as ref
from jaxmon.reference.tuning import e_m_per_joint


def test_tuning_duck_typing_and_tables():
    tp = ref.load_tuning("fig7a")
    assert (tp.m_max, tp.m_c, tp.a, tp.epsilon, tp.zeta, tp.xi, tp.e_m, tp.iota) == (
        10, 10, 30.0, 0.042, 0.1, 0.1, 0.033, 0.1,
    )  # fmt: skip
    assert ref.load_tuning("fig8b").e_m == 0.2 and ref.load_tuning("fig7c").zeta == 0.11
    ns = types.SimpleNamespace(**vars(tp))
    assert ref.as_tuning(ns) == tp == ref.as_tuning(dict(vars(tp)))
    with pytest.raises(ValueError, match="unknown tuning 'fig9'.*fig7a"):
        ref.load_tuning("fig9")


def test_tuning_from_toml(tmp_path):
    p = tmp_path / "t.toml"
    p.write_text(
        "m_max = 3\nm_c = 1\na = 5.0\nepsilon = 0.2\nzeta = 0.1\nxi = 0.2\ne_m = 0.0\niota = 1\n"
    )
    assert ref.load_tuning(p) == ref.TuningParams(3, 1, 5.0, 0.2, 0.1, 0.2, 0.0, 1.0)


def test_jax_tuning_duck_typed():
    import jaxmon as jm

    assert ref.as_tuning(jm.tuning("fig7b")) == ref.load_tuning("fig7b")


def test_named_tables_are_the_model_file():
    import tomllib

    from jaxmon import models

    with open(models.path("tunings.toml"), "rb") as f:
        tables = tomllib.load(f)
    assert set(tables) == {"fig7a", "fig7b", "fig7c", "fig8a", "fig8b"}
    for name, row in tables.items():
        tp = ref.load_tuning(name)
        assert vars(tp) == {k: (int(v) if k in ("m_max", "m_c") else v) for k, v in row.items()}
        assert isinstance(tp.m_max, int) and isinstance(tp.e_m, float)


def test_every_jax_tuning_converts():
    import jaxmon as jm

    for name in ("fig7a", "fig7b", "fig7c", "fig8a", "fig8b"):
        assert ref.as_tuning(jm.tuning(name)) == ref.load_tuning(name), name
    per_joint = ref.as_tuning(jm.tuning("fig7b").replace(e_m=np.array([0.1, 0.2, 0.3])))
    assert per_joint.e_m == (0.1, 0.2, 0.3)


def _row(**kw):
    return {**vars(ref.load_tuning("fig7b")), **kw}


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"m_max": 1.5}, r"^tuning.m_max = 1.5; allowed: an integer >= 1$"),
        ({"m_max": 0}, r"^tuning.m_max = 0.0; allowed: an integer >= 1$"),
        ({"m_c": -1}, r"^tuning.m_c = -1.0; allowed: an integer >= 0$"),
        ({"a": 0.0}, r"^tuning.a = 0.0; allowed: a finite value > 0$"),
        ({"xi": float("nan")}, r"^tuning.xi = nan; allowed: a finite value > 0$"),
        ({"iota": float("inf")}, r"^tuning.iota = inf; allowed: a finite value > 0$"),
        ({"e_m": -0.1}, r"^tuning.e_m = -0.1; allowed: a finite value >= 0 \(every joint\) or"),
        ({"e_m": [0.1, -0.2]}, r"entry 2 \(joint 2\) = -0.2; allowed: finite values >= 0$"),
        ({"e_m": []}, r"allowed: a finite value >= 0 \(every joint\) or a non-empty list"),
        ({"e_m": [0.1, True]}, r"^tuning.e_m = \[0.1, True\]; allowed"),
        ({"zeta": "x"}, r"^tuning.zeta = 'x' is not a real scalar$"),
        ({"epsilon": None}, r"^tuning.epsilon = None is not a real scalar$"),
    ],
)
def test_bad_values_name_the_field(kw, match):
    with pytest.raises(ValueError, match=match):
        ref.as_tuning(_row(**kw))


def test_missing_field_and_lenient_python_values():
    d = _row()
    del d["zeta"]
    with pytest.raises(ValueError, match=r"^tuning lacks field 'zeta'; needs m_max, m_c, a"):
        ref.as_tuning(d)
    # Python objects are converted as numbers ("10" -> 10); a file is stricter (test_models.py)
    assert ref.as_tuning(_row(m_max="15", a=np.float32(18.0))) == ref.load_tuning("fig7b")


def test_e_m_per_joint():
    assert e_m_per_joint(ref.load_tuning("fig7b"), 3) == [0.1, 0.1, 0.1]
    tp = ref.as_tuning(_row(e_m=[0.1, 0.2, 0.3]))
    assert e_m_per_joint(tp, 3) == [0.1, 0.2, 0.3]
    with pytest.raises(ValueError, match=r"3 values for 7 joints; allowed: one value >= 0 \(every "
                                         r"joint\) or a list of 7 values >= 0$"):  # fmt: skip
        e_m_per_joint(tp, 7)


def test_per_joint_e_m_from_a_file(tmp_path):
    p = tmp_path / "t.toml"
    p.write_text("m_max = 3\nm_c = 1\na = 5.0\nepsilon = 0.2\nzeta = 0.1\nxi = 0.2\n"
                 "e_m = [0.01, 0.02, 0.03]\niota = 1\n")  # fmt: skip
    assert ref.load_tuning(p).e_m == (0.01, 0.02, 0.03)
    assert ref.load_tuning(str(p)) == ref.load_tuning(p)
