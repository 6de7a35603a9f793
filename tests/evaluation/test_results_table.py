"""The one results table: ``results.md``/terminal text (unchanged from before the renderer was shared) and the
report's HTML rows from the same cells."""

import copy

from endomotion.evaluation.results_table import format_results, results_table


def _m(mean, std, median, base):
    return {"mean": mean, "std": std, "median": median, "vs_taylor_o1": (mean - base) / base}


RESULTS = {
    "target": "estimator", "sigma": 1.84, "split": "test", "db": "/data/runs/cholec80_db", "library_version": "0.1.0",
    "subsets": {
        "anchor": {"n": 412, "methods": {"taylor_o1": _m(5.91, 3.20, 5.10, 5.91), "taylor_o2": _m(6.83, 3.95, 5.88, 5.91),
                                         "resnet18": _m(4.62, 2.71, 3.95, 5.91)},
                   "wilcoxon": {"taylor_o1 vs resnet18": {"statistic": 10233.0, "p": 1.2e-21},
                                "taylor_o1 vs taylor_o2": {"statistic": 30512.0, "p": 3.4e-05}}},
        "all": {"n": 2048, "methods": {"taylor_o1": _m(3.12, 2.40, 2.51, 3.12), "taylor_o2": _m(3.60, 2.90, 2.80, 3.12),
                                      "resnet18": _m(2.95, 2.10, 2.33, 3.12)},
                "wilcoxon": {"taylor_o1 vs resnet18": {"statistic": 801234.0, "p": 2.0e-06}}},
    },
}

# format_results of evaluate.py before the table was shared with the report, for RESULTS
EXPECTED_ESTIMATOR = "MPD in px at 240x320 against the estimator on split 'test' (sigma 1.84 px)\n\n| method | anchor MPD (mean ± std) | vs O(1) | all MPD (mean ± std) | vs O(1) |\n|---|---|---|---|---|\n| taylor_o1 | 5.91 ± 3.20 | +0.0 % | 3.12 ± 2.40 | +0.0 % |\n| taylor_o2 | 6.83 ± 3.95 | +15.6 % | 3.60 ± 2.90 | +15.4 % |\n| resnet18 | 4.62 ± 2.71 | -21.8 % | 2.95 ± 2.10 | -5.4 % |\n\nanchor sequences: 412, all sequences: 2048\n- Wilcoxon anchor: taylor_o1 vs resnet18: p = 1.2e-21\n- Wilcoxon anchor: taylor_o1 vs taylor_o2: p = 3.4e-05\n- Wilcoxon all: taylor_o1 vs resnet18: p = 2e-06"

# ... and for RESULTS against the truth with estimator inputs, resnet18 missing from the anchor subset
EXPECTED_TRUTH = "MPD in px at 240x320 against the truth on split 'test' (sigma 1.84 px, recall motions from the estimator)\n\n| method | anchor MPD (mean ± std) | vs O(1) | all MPD (mean ± std) | vs O(1) |\n|---|---|---|---|---|\n| taylor_o1 | 5.91 ± 3.20 | +0.0 % | 3.12 ± 2.40 | +0.0 % |\n| taylor_o2 | 6.83 ± 3.95 | +15.6 % | 3.60 ± 2.90 | +15.4 % |\n| resnet18 | nan ± nan | +nan % | 2.95 ± 2.10 | -5.4 % |\n\nanchor sequences: 412, all sequences: 2048\n- Wilcoxon anchor: taylor_o1 vs resnet18: p = 1.2e-21\n- Wilcoxon anchor: taylor_o1 vs taylor_o2: p = 3.4e-05\n- Wilcoxon all: taylor_o1 vs resnet18: p = 2e-06"


def _truth_results() -> dict:
    r = copy.deepcopy(RESULTS)
    r.update(target="truth", inputs="estimator")
    del r["subsets"]["anchor"]["methods"]["resnet18"]
    return r


class TestFormatResults:
    def test_known_answer(self):
        assert format_results(RESULTS) == EXPECTED_ESTIMATOR

    def test_known_answer_truth_target_and_missing_method(self):
        assert format_results(_truth_results()) == EXPECTED_TRUTH

    def test_evaluate_module_reexports_it(self):
        from endomotion.evaluation import evaluate

        assert evaluate.format_results is format_results


class TestResultsTable:
    def test_markdown_is_the_table_of_format_results(self):
        md = results_table(RESULTS).markdown()
        assert "\n".join(md) in format_results(RESULTS)

    def test_best_mean_per_subset(self):
        t = results_table(RESULTS)
        assert [r[0] for r in t.rows] == ["taylor_o1", "taylor_o2", "resnet18"]
        assert t.best[2] == [False, True, False, True, False] and not any(t.best[0]) and not any(t.best[1])

    def test_html_has_the_same_cells(self):
        t = results_table(RESULTS)
        page = "\n".join(t.html("results-table"))
        assert page.startswith('<table id="results-table">')
        for row in t.rows:
            for cell in row:
                assert cell in page
        assert page.count('class="best"') == 2

    def test_tolerates_missing_subsets(self):
        t = results_table({"subsets": {"all": {"methods": {"m": {"mean": 1.0, "std": 0.5, "vs_taylor_o1": 0.0}}}}})
        assert t.rows == [["m", "nan ± nan", "+nan %", "1.00 ± 0.50", "+0.0 %"]]

    def test_report_layout_adds_the_median_of_each_subset(self):
        t = results_table(RESULTS, median=True)
        assert t.header == ("method", "anchor MPD (mean ± std)", "median", "vs O(1)", "all MPD (mean ± std)", "median",
                            "vs O(1)")
        plain = results_table(RESULTS)
        for row, short in zip(t.rows, plain.rows):
            assert [row[0], row[1], row[3], row[4], row[6]] == short
            assert row[2] == f"{RESULTS['subsets']['anchor']['methods'][row[0]]['median']:.2f}"
        assert sum(map(sum, t.best)) == sum(map(sum, plain.best))

