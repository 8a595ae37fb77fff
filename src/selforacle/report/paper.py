"""The report's comparison with the paper, decided from the stored numbers: why the three protocols differ, and
where this study agrees with the paper's Table 1 and research questions."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import pandas as pd

from selforacle.report.tables import fmt, with_ci

EPSILONS = (0.05, 0.01)

#: The paper's Table 1 totals (AUC-PRC, AUC-ROC, nominal FPR at 0.05 and 0.01), for the comparison section.
PAPER_TOTALS = {
    "VAE": (0.320, 0.924, 0.046, 0.002), "DAE": (0.301, 0.911, 0.045, 0.009), "SAE": (0.312, 0.907, 0.052, 0.002),
    "CAE": (0.255, 0.864, 0.022, 0.0), "LSTM": (0.329, 0.915, 0.0, 0.0), "DeepRoad": (0.159, 0.799, 0.054, 0.040),
}


def _paper_key(name: str) -> str:
    return "DeepRoad" if name.startswith("DeepRoad") else name


def comparison_markdown(rows: list[dict[str, Any]], rq2: pd.DataFrame) -> list[str]:
    """Where this study agrees or disagrees with the paper, decided from the numbers: the paper-protocol totals
    (the metric the paper's Table 1 used) beside the paper's, monitor by monitor."""
    total = [r for r in rows if r["scope"] == "total"]
    lines = ["## Agreement with the paper", ""]
    if not total:
        return lines + ["No results."]

    def prc(r: dict[str, Any]) -> float:
        value = r.get("paper/auc_prc")
        return -1.0 if value is None or math.isnan(value) else value

    ranked = sorted(total, key=lambda r: -prc(r))
    lines += ["AUCs under the paper protocol (the 2020 scripts' sweep, which the paper's Table 1 reports) with 95% "
              "bootstrap intervals over runs, beside the paper's Table 1 totals; the strict AUCs for reference.", "",
              "| monitor | AUC-PRC paper protocol | paper | AUC-ROC paper protocol | paper | AUC-PRC strict | "
              "AUC-ROC strict | nominal FPR 0.05 here | paper |", "|---|---|---|---|---|---|---|---|---|"]
    for r in ranked:
        p = PAPER_TOTALS.get(_paper_key(r["monitor"]))
        paper = [fmt(v) for v in p] if p else ["n.a."] * 4
        lines.append(f"| {r['monitor']} | {with_ci(r, 'paper', 'auc_prc')} | {paper[0]} | "
                     f"{with_ci(r, 'paper', 'auc_roc')} | {paper[1]} | {fmt(r.get('strict/auc_prc'))} | "
                     f"{fmt(r.get('strict/auc_roc'))} | {fmt(r.get('nominal_fpr@0.05'))} | {paper[2]} |")
    lines.append("")
    if prc(ranked[0]) < 0:
        lines.append("- **RQ1 (effectiveness).** No AUC: the unexpected-condition runs have no anomalous window "
                     "(no misbehaviour far enough into a run), or too few windows for the paper's sweep, so nothing "
                     "can be compared with the paper.")
    else:
        lines.append(f"- **RQ1 (effectiveness).** Best AUC-PRC under the paper protocol here: "
                     f"{ranked[0]['monitor']}. In the paper LSTM (0.329) and VAE (0.320) were best and CAE the weakest "
                     f"autoencoder; here the order is {', '.join(r['monitor'] for r in ranked)}.")
    checks = []
    for r in total:
        for eps in EPSILONS:
            fpr = r.get(f"nominal_fpr@{eps}")
            if fpr is not None:
                checks.append(f"{r['monitor']} {fpr:.3f} at {eps}")
    lines.append("- **Gamma model (nominal FPR beside epsilon).** " + ("; ".join(checks) or "no nominal runs") +
                 ". The paper found values near epsilon at 0.05 and near zero at 0.01; window FPR is not a per-frame "
                 "rate (a window alarms when any of its 30 frames does), see the per-frame alarm rates above.")
    if len(rq2):
        trend = []
        paper_rq2 = rq2[rq2["protocol"] == "paper"] if "protocol" in rq2 else rq2
        for name, part in paper_rq2.groupby("monitor", sort=False):
            vals = part["auc_prc"].dropna().to_numpy()
            if len(vals) >= 2:
                trend.append(f"{name} {vals[0]:.3f} at {part['reaction_s'].iloc[0]:.0f} s -> {vals[-1]:.3f} at "
                             f"{part['reaction_s'].iloc[-1]:.0f} s")
        lines.append("- **RQ2 (prediction over time, paper protocol).** " + ("; ".join(trend) or "no AUC-PRC defined")
                     + ". The paper reports AUC-PRC decreasing as the reaction period grows, with useful prediction "
                     "several seconds ahead.")
    deeproad = [r for r in total if r["monitor"].startswith("DeepRoad")]
    if deeproad:
        d = deeproad[0]
        others = [prc(r) for r in total if not r["monitor"].startswith("DeepRoad") and prc(r) >= 0]
        verdict = "below" if others and prc(d) >= 0 and prc(d) < max(others) else "not below"
        lines.append(f"- **RQ3 (DeepRoad).** {d['monitor']}: AUC-PRC {with_ci(d, 'paper', 'auc_prc')} (paper "
                     f"protocol), {verdict} the best autoencoder; the paper found DeepRoad clearly worse (0.159 vs "
                     "0.329) and far more expensive. "
                     + ("This row used a stand-in, not ImageNet VGG19: it is not DeepRoad."
                        if "stand-in" in d["monitor"] else ""))
    else:
        lines.append("- **RQ3 (DeepRoad).** Not run: no VGG19 weights and no stand-in were given.")
    return lines



def why_they_differ(rows: list[dict[str, Any]], left_out: Mapping[str, float | None]) -> list[str]:
    """The paragraph that explains the gap between the strict and the paper AUCs, with this study's numbers."""
    total = [r for r in rows if r["scope"] == "total" and r.get("paper/auc_roc") is not None]
    if not total:
        return []
    pairs = "; ".join(f"{r['monitor']} {fmt(r.get('strict/auc_roc'))} strict vs {fmt(r.get('paper/auc_roc'))} "
                      f"paper" for r in total)
    shares = "; ".join(f"{name} {share:.0%}" for name, share in left_out.items() if share is not None)
    return ["## Why the protocols differ", "",
            "On this simulator each unexpected condition builds up in 60-s phases, and the autoencoders' errors "
            "follow the condition's intensity (see the timelines): late in a phase, long streaks of consecutive "
            "normal windows score as high as the anomalous windows, so strictly they are false positives at every "
            "threshold that catches the anomalies, and the strict AUCs are low. The 2020 scripts apply the "
            "'consecutive false positives count once' rule at every threshold of their sweep: a normal window after "
            "an alarming normal window is counted neither FP nor TN, so at low thresholds most of a streak leaves "
            "both the numerator and the denominator of the FPR, which stays low, and the ROC and PR areas grow. "
            f"At the median window score as threshold, the paper rule leaves out {shares or 'n.a.'} of the normal "
            f"windows. AUC-ROC (total): {pairs}. The nominal protocol takes its negatives from the nominal runs, "
            "where the error stays low, and so measures separation from nominal driving rather than from the "
            "normal windows of a degraded run.", ""]
