//! Forecast quality as the paper reports it (Table "Segmentation metrics"; definitions in
//! DESIGN.md "Metrics"): per future frame t, mean class accuracy (the mean over the 3 classes
//! of per-class pixel recall) and mean IoU over the 3 classes. models/forecaster.py computes
//! the same two numbers from the same confusion matrices during training.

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
        let mut accuracy = Vec::new();
        let mut miou = Vec::new();
        for m in &self.counts {
            let (mut acc, mut iou) = (0.0, 0.0);
            for (c, row) in m.iter().enumerate() {
                let tp = row[c] as f64;
                let truth = row.iter().sum::<u64>() as f64;
                let predicted = m.iter().map(|r| r[c]).sum::<u64>() as f64;
                acc += tp / truth.max(1.0);
                iou += tp / (truth + predicted - tp).max(1.0);
            }
            accuracy.push(acc / CLASSES as f64);
            miou.push(iou / CLASSES as f64);
        }
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        QualityReport {
            accuracy_avg: mean(&accuracy),
            miou_avg: mean(&miou),
            accuracy,
            miou,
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
    }
}
