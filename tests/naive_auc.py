"""The naive AUCs both evaluation test modules compare against: Mann-Whitney AUC-ROC and average precision by loops."""


def ref_auc(pos, neg):
    """(AUC-ROC, AUC-PRC) of positive and negative scores by loops; (None, None) when a class is empty."""
    if not pos or not neg:
        return None, None
    wins = sum(1.0 if p > q else 0.5 if p == q else 0.0 for p in pos for q in neg)
    roc = wins / (len(pos) * len(neg))
    ap, prev_recall = 0.0, 0.0
    for th in sorted(set(pos) | set(neg), reverse=True):
        tp = sum(p >= th for p in pos)
        fp = sum(q >= th for q in neg)
        recall = tp / len(pos)
        ap += (recall - prev_recall) * tp / (tp + fp)
        prev_recall = recall
    return roc, ap
