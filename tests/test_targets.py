import math

from selforacle.evaluation.targets import families, family, target_lines, targets


def row(monitor, roc, prc, f3=None, scope="total"):
    return {"scope": scope, "monitor": monitor, "strict/auc_roc": roc, "strict/auc_prc": prc,
            "nominal/f3@0.05": f3}


KINDS = {"SAE": "plain", "LSTM": "plain", "MCDROPOUT": "white-box", "LSTM-TREND": "new", "COMBO": "new",
         "DeepRoad": "other"}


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
    assert target_lines([row("SAE", 0.7, 0.08)], {"SAE": "plain"}) == []
    found = targets([row("SAE", 0.7, 0.08), row("MCDROPOUT", float("nan"), None)], KINDS)
    assert all(t.reached is None and not t.met for t in found)


def test_family_reads_the_white_box_flag_not_a_list_of_kinds():
    assert [family(k) for k in ("sae", "mcdropout-trend", "combo", "deeproad", "attention")] == [
        "plain", "new", "new", "other", "other"]
    assert family("attention", white_box=True) == family("my-plugin-kind", white_box=True) == "white-box"
    stored = [{"name": "MCDROPOUT", "kind": "mcdropout", "white_box": True}, {"name": "SAE", "kind": "sae"}]
    assert families(stored) == {"MCDROPOUT": "white-box", "SAE": "plain"}  # results without the flag: not white-box


def test_report_section_counts_the_targets_met():
    rows = [row("SAE", 0.6, 0.08), row("MCDROPOUT", 0.9, 0.1, 0.95)]
    lines = target_lines(rows, KINDS)
    assert lines[0].startswith("## White-box") and lines[2].startswith("3 of 5 targets met")
    assert sum("**not met**" in line for line in lines) == 2  # 1.25x of the plain AUC-PRC asked 2x and 1.5x


def test_monitor_info_stores_the_registry_white_box_flag():
    from selforacle.evaluation.study_results import MonitorInfo, monitor_info

    class Fitted:
        filter_k_, gamma_ = 3, None

        def __init__(self, kind):
            self.kind = kind

        def threshold(self, epsilon):
            return 1.0

    infos = [monitor_info(k, Fitted(k), epsilons=(0.05,)) for k in ("mcdropout", "sae-gradient")]
    assert [i.white_box for i in infos] == [True, False]
    assert MonitorInfo.from_dict(infos[0].to_dict()).white_box  # kept through results.json
    assert families([i.to_dict() for i in infos]) == {"MCDROPOUT": "white-box", "SAE-GRADIENT": "other"}
