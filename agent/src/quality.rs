//! Forecast quality as the paper reports it (Table "Segmentation metrics"; definitions in
//! docs/design.md, "Metrics"): per future frame t, mean class accuracy (the mean over the 3 classes
//! of per-class pixel recall) and mean IoU over the 3 classes. models/forecaster.py computes
//! the same two numbers from the same confusion matrices during training. The per-class
//! recall and IoU behind them are reported too: the means hide which class fails (on
//! CrissCross it is `allo`, other vehicles).

use mate_wire::defaults::CLASSES;
use serde::{Deserialize, Serialize};

/// Confusion counts [t][true class][predicted class].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Confusion {
    counts: Vec<[[u64; CLASSES]; CLASSES]>,
}

#[derive(Clone, Debug, Serialize)]
pub struct QualityReport {
    pub accuracy: Vec<f64>,
    pub miou: Vec<f64>,
    pub accuracy_avg: f64,
    pub miou_avg: f64,
    /// Per future frame, per class (null, ego, allo): pixel recall.
    pub recall: Vec<[f64; CLASSES]>,
    /// Per future frame, per class: IoU.
    pub iou: Vec<[f64; CLASSES]>,
}

/// Class names in label order.
pub const CLASS_NAMES: [&str; CLASSES] = ["null", "ego", "allo"];

impl QualityReport {
    /// The table's rows: (metric, value per future frame, average over the frames). The
    /// paper's two means first, then recall and IoU per class.
    pub fn rows(&self) -> Vec<(String, Vec<f64>, f64)> {
        let mut rows = vec![
            (
                "mean accuracy".to_string(),
                self.accuracy.clone(),
                self.accuracy_avg,
            ),
            ("mean IoU".to_string(), self.miou.clone(), self.miou_avg),
        ];
        for (metric, per_class) in [("recall", &self.recall), ("IoU", &self.iou)] {
            for (c, class) in CLASS_NAMES.iter().enumerate() {
                let values: Vec<f64> = per_class.iter().map(|v| v[c]).collect();
                let avg = mean(&values);
                rows.push((format!("{class} {metric}"), values, avg));
            }
        }
        rows
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

impl Confusion {
    pub fn new(t_future: usize) -> Self {
        Self {
            counts: vec![[[0; CLASSES]; CLASSES]; t_future],
        }
    }

    /// Adds one forecast: `probs` [T][3][cells] and `labels` [T][cells].
    pub fn add(&mut self, probs: &[f32], labels: &[u8]) {
        let t_future = self.counts.len();
        let cells = labels.len() / t_future;
        for (t, counts) in self.counts.iter_mut().enumerate() {
            let p = &probs[t * CLASSES * cells..(t + 1) * CLASSES * cells];
            for (i, &truth) in labels[t * cells..(t + 1) * cells].iter().enumerate() {
                let (p0, p1, p2) = (p[i], p[cells + i], p[2 * cells + i]);
                // argmax with ties to the lower class, as numpy's argmax does
                let pred = if p0 >= p1 && p0 >= p2 {
                    0
                } else if p1 >= p2 {
                    1
                } else {
                    2
                };
                counts[(truth as usize).min(CLASSES - 1)][pred] += 1;
            }
        }
    }

    /// Adds one forecast given as labels: `predicted` and `labels` both [T][cells].
    pub fn add_labels(&mut self, predicted: &[u8], labels: &[u8]) {
        let t_future = self.counts.len();
        let cells = labels.len() / t_future;
        for (t, counts) in self.counts.iter_mut().enumerate() {
            let frame = t * cells..(t + 1) * cells;
            for (&truth, &pred) in labels[frame.clone()].iter().zip(&predicted[frame]) {
                counts[(truth as usize).min(CLASSES - 1)][(pred as usize).min(CLASSES - 1)] += 1;
            }
        }
    }

    /// Adds another's counts (same T⁺).
    pub fn merge(&mut self, other: &Confusion) {
        for (a, b) in self.counts.iter_mut().zip(&other.counts) {
            for (ra, rb) in a.iter_mut().zip(b) {
                for (x, y) in ra.iter_mut().zip(rb) {
                    *x += y;
                }
            }
        }
    }

    pub fn report(&self) -> QualityReport {
        let mut recall = Vec::new();
        let mut iou = Vec::new();
        for m in &self.counts {
            let (mut r, mut u) = ([0.0; CLASSES], [0.0; CLASSES]);
            for (c, row) in m.iter().enumerate() {
                let tp = row[c] as f64;
                let truth = row.iter().sum::<u64>() as f64;
                let predicted = m.iter().map(|r| r[c]).sum::<u64>() as f64;
                r[c] = tp / truth.max(1.0);
                u[c] = tp / (truth + predicted - tp).max(1.0);
            }
            recall.push(r);
            iou.push(u);
        }
        let accuracy: Vec<f64> = recall.iter().map(|r| mean(r)).collect();
        let miou: Vec<f64> = iou.iter().map(|u| mean(u)).collect();
        QualityReport {
            accuracy_avg: mean(&accuracy),
            miou_avg: mean(&miou),
            accuracy,
            miou,
            recall,
            iou,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_metrics() {
        // One frame, four cells: truths [0, 0, 1, 2], predictions [0, 1, 1, 0].
        let mut conf = Confusion::new(1);
        let cells = 4;
        let mut probs = vec![0f32; 3 * cells];
        for (i, pred) in [0, 1, 1, 0].into_iter().enumerate() {
            probs[pred * cells + i] = 1.0;
        }
        conf.add(&probs, &[0, 0, 1, 2]);
        let r = conf.report();
        // recall: null 1/2, ego 1/1, allo 0/1
        assert!((r.accuracy[0] - 0.5).abs() < 1e-12);
        // IoU: null 1/(2+2-1) = 1/3, ego 1/(1+2-1) = 1/2, allo 0
        assert!((r.miou[0] - (1.0 / 3.0 + 0.5) / 3.0).abs() < 1e-12);
        assert_eq!(r.recall[0], [0.5, 1.0, 0.0]);
        assert_eq!(r.iou[0], [1.0 / 3.0, 0.5, 0.0]);
        let rows = r.rows();
        assert_eq!(rows[4].0, "allo recall");
        assert_eq!(rows[4].1, vec![0.0]);
    }
}
