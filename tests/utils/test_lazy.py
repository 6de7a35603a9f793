import subprocess
import sys

import pytest

from endomotion.utils.lazy import lazy_exports


def test_names_resolve_and_unknown_ones_raise():
    getattr_, names = lazy_exports("endomotion.geometry", {"corner_norm": ".metrics"})
    from endomotion.geometry.metrics import corner_norm

    assert names == ["corner_norm"] and getattr_("corner_norm") is corner_norm
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        getattr_("nothing")


@pytest.mark.slow
def test_packages_export_their_flows_without_loading_torch_on_import():
    code = ("import sys, endomotion.evaluation, endomotion.estimation\n"
            "print('torch' in sys.modules)\n"
            "from endomotion.evaluation import run_evaluation\n"
            "from endomotion.estimation import build_estimators\n"
            "print(run_evaluation.__module__, build_estimators.__module__)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=True)
    assert r.stdout.split() == ["False", "endomotion.evaluation.run", "endomotion.estimation.registry"]
