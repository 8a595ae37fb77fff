"""The issue-12 targets from Table 1's total rows: best per family, multiples of the best plain autoencoder, verdicts."""

from selforacle.evaluation.targets import family, target_lines, targets


def _row(monitor, prc, roc, f3=float("nan"), scope="total"):
    return {"scope": scope, "monitor": monitor, "strict/auc_prc": prc, "strict/auc_roc": roc, "nominal/f3@0.05": f3}


KINDS = {"SAE": "sae", "VAE": "vae", "MC-Dropout": "mcdropout", "MC-Dropout trend": "mcdropout-trend",
         "DeepRoad": "deeproad"}


def test_families_follow_the_kind_not_the_display_name():
    assert [family(k) for k in ("sae", "lstm", "ensemble", "attention-derivative", "vae-trend", "combo", "deeproad")] \
        == ["plain", "plain", "white-box", "white-box", "new", "new", "other"]


def test_targets_take_the_best_of_each_family_and_state_the_shortfall():
    rows = [_row("SAE", 0.08, 0.60), _row("VAE", 0.10, 0.62), _row("MC-Dropout", 0.12, 0.70, 0.5),
            _row("MC-Dropout trend", 0.25, 0.90, 0.95), _row("DeepRoad", 0.9, 0.99, 0.99),
            _row("SAE", 0.9, 0.99, scope="dave2")]
    found = targets(rows, KINDS)
    new_roc = found[0]
    assert (new_roc.monitor, new_roc.reached, new_roc.met) == ("MC-Dropout trend", 0.90, True)
    white_roc = next(t for t in found if t.what.startswith("Best white-box kind alone, strict AUC-ROC"))
    assert (white_roc.monitor, white_roc.reached, white_roc.met) == ("MC-Dropout", 0.70, False)
    assert "short by 0.100" in white_roc.line()
    multiples = [t for t in found if "multiple" in t.what]
    assert [round(t.reached, 6) for t in multiples] == [2.5, 1.2]  # over VAE's 0.10, not DeepRoad's 0.9
    assert "VAE 0.100" in multiples[0].what
    assert found[-1].monitor == "MC-Dropout trend" and found[-1].met
    assert len(found) == 5


def test_no_section_without_white_box_or_trend_monitors():
    assert target_lines([_row("SAE", 0.08, 0.6), _row("VAE", 0.1, 0.6)], KINDS) == []
    lines = target_lines([_row("SAE", 0.08, 0.6), _row("MC-Dropout", 0.2, 0.9, 0.95)], KINDS)
    assert lines[0].startswith("## White-box") and lines[2].startswith("5 of 5 targets met")
    lines = target_lines([_row("SAE", 0.08, 0.6), _row("MC-Dropout", 0.1, 0.9, 0.95)], KINDS)
    assert lines[2].startswith("3 of 5 targets met") and sum("**not met**" in line for line in lines) == 2
