"""``jaxmon params`` and the ``--param NAME=VALUE`` flag (``add_param_flag``, ``params_from_args``):
every leaf listed with its shape and default (parsed back and compared with ``jm.default_params``),
overrides applied to exactly the named leaf, and each bad override a one-line UsageError."""

import argparse

import jax
import numpy as np
import pytest

import jaxmon as jm
from jaxmon._src.model.params import get_leaf, leaf_names, leaves
from jaxmon.cli import UsageError, main
from jaxmon.cli.params import add_param_flag, params_from_args


def test_params_command_lists_every_leaf(capsys):
    from jaxmon.cli import main

    assert main(["params"]) == 0
    out = capsys.readouterr().out
    for name in leaf_names(jm.default_params()):
        assert f"\n{name} " in out, name


def _table(out: str) -> dict:
    rows = {}
    for line in out.splitlines()[1:-1]:
        name, shape, value = line.split(None, 2)
        rows[name] = (shape, [float(v) for v in value.strip("[]").split(", ")])
    return rows


def test_listed_defaults_are_the_params(capsys):
    assert main(["params"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0].split() == ["leaf", "shape", "default"]
    rows = _table(out)
    lv = leaves(jm.default_params())
    assert list(rows) == list(lv)
    for name, v in lv.items():
        a = np.asarray(v)
        shape, vals = rows[name]
        assert shape == ("()" if a.ndim == 0 else f"[{', '.join(map(str, a.shape))}]"), name
        np.testing.assert_allclose(vals, a.ravel(), rtol=5e-6, err_msg=name)  # 6 digits printed


def test_float32_listing(capsys):
    try:
        assert main(["params", "--dtype", "float32"]) == 0
    finally:
        jax.config.update("jax_enable_x64", True)  # the command sets x64 for its process
    rows = _table(capsys.readouterr().out)
    assert list(rows) == leaf_names(jm.default_params())


def _parse(*items):
    p = argparse.ArgumentParser()
    add_param_flag(p)
    return p.parse_args([a for it in items for a in ("--param", it)])


def test_overrides_set_exactly_the_named_leaves():
    cfg = jm.SimConfig()
    base = jm.default_params(cfg)
    p = params_from_args(_parse("world.robot.K[1]=9000", "control.f_press = 30"), cfg)
    K0, K = np.asarray(get_leaf(base, "world.robot.K")), np.asarray(get_leaf(p, "world.robot.K"))
    np.testing.assert_array_equal(K, [K0[0], 9000.0, K0[2]])
    assert float(get_leaf(p, "control.f_press")) == 30.0
    changed = [n for n in leaf_names(base)
               if not np.array_equal(get_leaf(base, n), get_leaf(p, n))]  # fmt: skip
    assert changed == ["world.robot.K", "control.f_press"]
    assert params_from_args(argparse.Namespace(), cfg) is not None  # a command without the flag


@pytest.mark.parametrize(
    ("item", "match"),
    [
        ("control.f_press", r"^--param 'control.f_press'; allowed: NAME=VALUE, e.g. control"),
        ("control.f_press=abc", r"^--param 'control.f_press=abc': 'abc' is not a number$"),
        ("world.kc=3", r"^--param 'world.kc=3': unknown parameter 'world.kc'; allowed: believed"),
        ("world.robot.K[3]=1", r"allowed indices: 0 .. 2"),
        ("world.robot.K[0]=-5", r"^--param: .*allowed: > 0"),
    ],
)
def test_bad_overrides(item, match):
    with pytest.raises(UsageError, match=match) as e:
        params_from_args(_parse(item), jm.SimConfig())
    assert "\n" not in str(e.value)
