import numpy as np
import pytest

from showctl.control.backends import BACKENDS, get_backend
from showctl.control.backends.base import BackendSpec, standard_form
from showctl.control.build import build_batch
from showctl.control import ControllerConfig
from showctl.errors import BackendNotFound, ShowctlError

from .conftest import single


def test_unknown_backend_is_a_clear_error():
    with pytest.raises(BackendNotFound) as e:
        get_backend("gurobi-please")
    assert "highs" in e.value.hint
    assert isinstance(e.value, ShowctlError)


def test_missing_package_gives_install_hint(monkeypatch):
    monkeypatch.setitem(BACKENDS, "ghost", BackendSpec("x", "Y", "no_such_package_xyz", "pip install ghost", ""))
    with pytest.raises(BackendNotFound) as e:
        get_backend("ghost")
    assert e.value.hint == "pip install ghost"


def test_standard_form_is_the_lp():
    cfg = ControllerConfig(d_safe_m=2.0)
    batch, _, _ = build_batch(single([0, 0, 2, 0.4], [1, 0, 0, 0], [2, 0, 2, 0], [0, 0, 0, 0],
                                     peers=[[1.5, 0.5, 2], [-1, -1, 2]]), cfg)
    p = batch.problem(0)
    sf = standard_form(p)
    a = sf.dense()
    # any v and the tightest t, ε reproduce the objective through c·x
    v = np.array([0.3, -0.2, 0.1, 0.05])
    t = np.abs(v - p.v_pid)
    eps = p.slacks(v)
    x = np.concatenate([v, t, eps])
    assert sf.c @ x == pytest.approx(p.objective(v))
    ax = a @ x
    assert np.all(ax >= sf.row_lo - 1e-12)
    # the box rows (8, 9) hold exactly B v
    np.testing.assert_allclose(ax[8:10], p.box_values(v)[:2])


def test_highs_creation_prints_nothing(capfd):
    get_backend("highs")
    out, _ = capfd.readouterr()
    assert "HiGHS" not in out
