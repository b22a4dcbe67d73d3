"""design_observer validates its parameters with messages that name them."""

import pytest

from piezo_uio.errors import DesignError
from piezo_uio.observer.design import design_observer


@pytest.mark.parametrize("method", ["uio", "kalman"])
@pytest.mark.parametrize("bandwidth, needle", [(-5.0, "positive"), (0.0, "positive"), (20000.0, "Nyquist"),
                                               (float("nan"), "positive")])
def test_bad_bandwidth_is_refused(method, bandwidth, needle):
    with pytest.raises(DesignError, match=needle) as exc:
        design_observer("paper", method=method, bandwidth=bandwidth)
    assert "bandwidth" in str(exc.value)


@pytest.mark.parametrize("kw, needle", [({"noise_rms": 0.0}, "noise_rms"), ({"method": "foo"}, "method"),
                                        ({"tau_f": -1e-4}, "tau_f")])
def test_bad_parameters_are_named(kw, needle):
    with pytest.raises(DesignError, match=needle):
        design_observer("paper", **kw)
