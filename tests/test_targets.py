import math

from selforacle.evaluation.targets import family, target_lines, targets


def row(monitor, roc, prc, f3=None, scope="total"):
    return {"scope": scope, "monitor": monitor, "strict/auc_roc": roc, "strict/auc_prc": prc,
            "nominal/f3@0.05": f3}


KINDS = {"SAE": "sae", "LSTM": "lstm", "MCDROPOUT": "mcdropout", "LSTM-TREND": "lstm-trend", "COMBO": "combo",
         "DeepRoad": "deeproad"}


def test_targets_compare_the_best_of_each_family_with_the_best_plain_autoencoder():
    rows = [row("SAE", 0.70, 0.08), row("LSTM", 0.75, 0.10), row("MCDROPOUT", 0.82, 0.14, 0.5),
            row("LSTM-TREND", 0.84, 0.25, 0.95), row("COMBO", 0.86, 0.18, 0.7), row("DeepRoad", 0.99, 0.9, 0.99),
            row("MCDROPOUT", 0.99, 0.99, 0.99, scope="dave2")]
    new_roc, new_prc, wb_roc, wb_prc, f3 = targets(rows, KINDS)
    assert (new_roc.monitor, new_roc.reached, new_roc.met) == ("COMBO", 0.86, True)  # not DeepRoad, not per model
    assert new_prc.monitor == "LSTM-TREND" and math.isclose(new_prc.reached, 2.5) and new_prc.met
    assert (wb_roc.monitor, wb_roc.met) == ("MCDROPOUT", True)
    assert wb_prc.monitor == "MCDROPOUT" and math.isclose(wb_prc.reached, 1.4) and not wb_prc.met
    assert (f3.monitor, f3.met) == ("LSTM-TREND", True)
    lines = target_lines(rows, KINDS)
    assert "4 of 5 targets met" in lines[2]
    assert any("not met**, short by 0.100" in line for line in lines)  # 1.5x asked, 1.4x reached


def test_no_section_without_new_monitors_and_nan_is_no_figure():
    assert target_lines([row("SAE", 0.7, 0.08)], {"SAE": "sae"}) == []
    found = targets([row("SAE", 0.7, 0.08), row("MCDROPOUT", float("nan"), None)], KINDS)
    assert all(t.reached is None and not t.met for t in found)


def test_family():
    assert [family(k) for k in ("sae", "attention-derivative", "mcdropout-trend", "combo", "deeproad")] == [
        "plain", "white-box", "new", "new", "other"]


def test_report_section_counts_the_targets_met():
    rows = [row("SAE", 0.6, 0.08), row("MCDROPOUT", 0.9, 0.1, 0.95)]
    lines = target_lines(rows, KINDS)
    assert lines[0].startswith("## White-box") and lines[2].startswith("3 of 5 targets met")
    assert sum("**not met**" in line for line in lines) == 2  # 1.25x of the plain AUC-PRC asked 2x and 1.5x
