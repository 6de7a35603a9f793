"""The results tables live in viz (no import up the layers); evaluation.results_table re-exports them."""

import subprocess
import sys


def test_the_order_of_the_subsets_is_the_protocols():
    from endomotion.evaluation.summary import SUBSETS
    from endomotion.viz.tables import SUBSET_ORDER

    assert SUBSET_ORDER == SUBSETS


def test_the_old_names_are_the_same_objects():
    from endomotion.evaluation import results_table as old
    from endomotion.viz import tables

    for name in old.__all__:
        assert getattr(old, name) is getattr(tables, name), name


def test_the_report_imports_no_evaluation_code():
    code = ("import sys, endomotion.viz.report, endomotion.viz.tables; "
            "print(sorted(m for m in sys.modules if m.startswith('endomotion.evaluation')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_the_report_markdown_is_results_md():
    from endomotion.viz.report import _md_results
    from endomotion.viz.tables import format_results

    from .samples import _results

    r = _results()
    assert "\n".join(_md_results(r)) == format_results(r)
