"""The paper's forecast metrics (docs/design.md, "Metrics"), in numpy alone, so that scoring an
export (score_export.py) needs no torch."""

import numpy as np

CLASSES = 3


class Confusion:
    """Per future frame confusion matrices; the paper's metrics (docs/design.md, "Metrics"):
    mean class accuracy = mean over classes of per-class recall; mean IoU over the 3 classes."""

    def __init__(self, t_future):
        self.m = np.zeros((t_future, CLASSES, CLASSES), dtype=np.int64)

    def add(self, pred, target):
        """pred, target: integer arrays [B, T, H, W]."""
        t_future = self.m.shape[0]
        for t in range(t_future):
            idx = target[:, t].reshape(-1).astype(np.int64) * CLASSES + pred[:, t].reshape(-1)
            self.m[t] += np.bincount(idx, minlength=CLASSES * CLASSES).reshape(CLASSES, CLASSES)

    def accuracy(self):
        m = self.m.astype(np.float64)
        recall = np.diagonal(m, axis1=1, axis2=2) / np.maximum(m.sum(axis=2), 1)
        return recall.mean(axis=1)

    def miou(self):
        m = self.m.astype(np.float64)
        tp = np.diagonal(m, axis1=1, axis2=2)
        union = m.sum(axis=2) + m.sum(axis=1) - tp
        return (tp / np.maximum(union, 1)).mean(axis=1)
