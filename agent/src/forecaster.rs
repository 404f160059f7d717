//! The occupancy forecaster Φ (paper eq. 1): an ONNX file run with tract.
//!
//! The model is loaded and optimised once for the fixed input shape [B, 2·T⁻, S, S] (B = 1 in
//! the runtime; the evaluation batches the vehicles of a frame); each frame runs the plan and
//! applies the softmax over each cell's three classes here, because the graph ends at the logits (an in-graph softmax over the class axis cost tract ~50 ms:
//! models/forecaster.py).

use mate_planner::Forecast;
use mate_wire::BevGrid;
use mate_wire::history::input_channels;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use tract_onnx::prelude::*;

#[derive(Debug, thiserror::Error)]
pub enum ForecasterError {
    #[error("{}: cannot read the forecaster model: {error}", path.display())]
    Read {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error(
        "{}: not a usable forecaster: {reason}; expected an ONNX model with input [1, {}, {s}, {s}] \
         (f32) and output logits [1, {}, {s}, {s}] (channel = t·3 + class)",
        path.display(), .input[1], .output[1], s = .input[2]
    )]
    Model {
        path: PathBuf,
        reason: String,
        input: [usize; 4],
        output: [usize; 4],
    },
    #[error("forecaster input has {got} values, expected {expected}")]
    InputSize { got: usize, expected: usize },
    #[error("forecaster inference failed: {0}")]
    Run(String),
}

/// The geometry every forecaster of a run shares: the scenario's raster and timing.
#[derive(Clone, Copy, Debug)]
pub struct ForecastShape {
    pub grid: BevGrid,
    pub t_past: usize,
    pub t_future: usize,
    /// The frame period, s (the kinematic roll-out's time step).
    pub frame_dt: f64,
}

impl ForecastShape {
    /// The shipped scenarios' geometry: the default grid, T⁻, T⁺ and frame period.
    pub fn shipped() -> Self {
        Self {
            grid: BevGrid::default(),
            t_past: mate_wire::defaults::T_PAST,
            t_future: mate_wire::defaults::T_FUTURE,
            frame_dt: mate_wire::defaults::FRAME_DT,
        }
    }

    /// Scenario `sc`'s.
    pub fn of(sc: &mate_scenario::Scenario) -> Self {
        Self {
            grid: sc.sensors.raster.grid(),
            t_past: sc.timing.t_past,
            t_future: sc.timing.t_future,
            frame_dt: sc.timing.frame_dt,
        }
    }
}

/// A loaded, optimised forecaster for one raster geometry.
pub struct Forecaster {
    plan: Arc<TypedRunnableModel>,
    grid: BevGrid,
    /// The network's input: [B, 2·T⁻, S, S], or [B, 2·T⁻ + T⁺, S, S] with the prior.
    input_shape: [usize; 4],
    t_past: usize,
    t_future: usize,
    /// For a network trained on the kinematic prior (`mate_track::prior`), which this adds
    /// after the History's channels.
    prior: Option<mate_track::Kinematic>,
}

impl Forecaster {
    /// Loads `path` for inputs of `t_past` frames on `grid` and outputs of `t_future` frames.
    pub fn load(path: &Path, shape: ForecastShape) -> Result<Self, ForecasterError> {
        Self::load_batched(path, shape, 1)
    }

    /// [`Forecaster::load`] for runs of `batch` samples at once ([`Forecaster::predict_batch`]).
    /// tract replaces the file's batch size by this one, so the same file serves every batch.
    pub fn load_batched(
        path: &Path,
        shape: ForecastShape,
        batch: usize,
    ) -> Result<Self, ForecasterError> {
        let ForecastShape {
            grid,
            t_past,
            t_future,
            frame_dt,
        } = shape;
        let s = grid.size;
        let batch = batch.max(1);
        let history_shape = [batch, input_channels(t_past), s, s];
        let output_shape = [batch, 3 * t_future, s, s];
        let bytes = std::fs::read(path).map_err(|error| ForecasterError::Read {
            path: path.to_owned(),
            error,
        })?;
        let model_error = |reason: String| ForecasterError::Model {
            path: path.to_owned(),
            reason,
            input: history_shape,
            output: output_shape,
        };
        let optimised = |input_shape: [usize; 4]| {
            tract_onnx::onnx()
                .model_for_read(&mut bytes.as_slice())?
                .with_input_fact(0, f32::fact(input_shape).into())?
                .into_optimized()
        };
        // The file says which input it takes only by fitting it: the History alone, or the
        // History and the prior's T⁺ planes.
        let with_prior = [batch, history_shape[1] + mate_track::prior::CHANNELS, s, s];
        let (model, input_shape, prior) = match optimised(history_shape) {
            Ok(m) => (m, history_shape, None),
            Err(e) => match optimised(with_prior) {
                Ok(m) => (m, with_prior, Some(())),
                Err(_) => return Err(model_error(format!("{e:#}"))),
            },
        };
        let fact = model
            .output_fact(0)
            .map_err(|e| model_error(format!("{e:#}")))?;
        let shape = fact.shape.as_concrete().map(|d| d.to_vec());
        if shape.as_deref() != Some(&output_shape[..]) || fact.datum_type != f32::datum_type() {
            return Err(model_error(format!(
                "its output is {:?} of {:?}",
                fact.shape, fact.datum_type
            )));
        }
        let plan = model
            .into_runnable()
            .map_err(|e| model_error(format!("{e:#}")))?;
        Ok(Self {
            plan,
            grid,
            input_shape,
            t_past,
            t_future,
            prior: prior.map(|()| mate_track::Kinematic::new(grid, t_past, frame_dt)),
        })
    }

    /// Whether the network reads the kinematic prior beside the History.
    pub fn reads_prior(&self) -> bool {
        self.prior.is_some()
    }

    pub fn grid(&self) -> &BevGrid {
        &self.grid
    }

    /// Values the input must hold: B·2·T⁻·S·S (the History's; the prior, if the network
    /// reads one, is added here).
    pub fn input_len(&self) -> usize {
        self.batch() * input_channels(self.t_past) * self.grid.cells()
    }

    /// B: how many samples one run takes.
    pub fn batch(&self) -> usize {
        self.input_shape[0]
    }

    /// Runs the raw network: `input` [B, 2·T⁻, S, S] → logits [B, 3·T⁺, S, S].
    pub fn logits(&self, input: &[f32]) -> Result<Vec<f32>, ForecasterError> {
        if input.len() != self.input_len() {
            return Err(ForecasterError::InputSize {
                got: input.len(),
                expected: self.input_len(),
            });
        }
        let run = |e: TractError| ForecasterError::Run(format!("{e:#}"));
        let input = self.network_input(input)?;
        let tensor = Tensor::from_shape(&self.input_shape, &input).map_err(run)?;
        let result = self.plan.run(tvec!(tensor.into())).map_err(run)?;
        let view = result[0].to_plain_array_view::<f32>().map_err(run)?;
        // Row-major, as tract's outputs are: one copy, where an element-wise walk of the
        // dynamic-rank view cost 7 % of a closed-loop run.
        let logits = match view.as_slice() {
            Some(values) => values.to_vec(),
            None => view.iter().copied().collect(),
        };
        clear_upper_simd_state();
        Ok(logits)
    }

    /// One frame: `input` [2·T⁻, S, S] (from `mate_wire::history::History`) → the forecast P,
    /// probabilities [T⁺][3][S][S]. For a batch of one.
    pub fn predict(&self, input: &[f32]) -> Result<Forecast, ForecasterError> {
        let mut probs = self.logits(input)?;
        softmax_classes(&mut probs, self.grid.cells());
        Forecast::new(self.grid, probs).map_err(|e| ForecasterError::Run(e.to_string()))
    }

    /// B frames at once: `inputs` [B, 2·T⁻, S, S] → B forecasts, in order.
    pub fn predict_batch(&self, inputs: &[f32]) -> Result<Vec<Forecast>, ForecasterError> {
        let mut probs = self.logits(inputs)?;
        softmax_classes(&mut probs, self.grid.cells());
        let per_sample = 3 * self.t_future * self.grid.cells();
        probs
            .chunks_exact(per_sample)
            .map(|p| {
                Forecast::new(self.grid, p.to_vec())
                    .map_err(|e| ForecasterError::Run(e.to_string()))
            })
            .collect()
    }

    pub fn t_future(&self) -> usize {
        self.t_future
    }

    /// `history` [B, 2·T⁻, S, S] as the network reads it: as it is, or each sample followed by
    /// its prior's T⁺ planes (what onnxruntime must be given to compare).
    pub fn network_input<'a>(
        &self,
        history: &'a [f32],
    ) -> Result<std::borrow::Cow<'a, [f32]>, ForecasterError> {
        let Some(k) = &self.prior else {
            return Ok(std::borrow::Cow::Borrowed(history));
        };
        let per_sample = history.len() / self.batch();
        let prior_len = mate_track::prior::CHANNELS * self.grid.cells();
        let mut out = vec![0f32; self.input_shape.iter().product()];
        for (h, o) in history
            .chunks_exact(per_sample)
            .zip(out.chunks_exact_mut(per_sample + prior_len))
        {
            o[..per_sample].copy_from_slice(h);
            mate_track::prior::floats(k, h, &mut o[per_sample..])
                .map_err(|e| ForecasterError::Run(e.to_string()))?;
        }
        Ok(std::borrow::Cow::Owned(out))
    }

    /// Time spent in each node of the optimised plan over `runs` inference runs on `input`,
    /// most expensive first (the bench's `--profile`).
    pub fn profile(&self, input: &[f32], runs: usize) -> Result<Vec<NodeTime>, ForecasterError> {
        let run = |e: TractError| ForecasterError::Run(format!("{e:#}"));
        let input = self.network_input(input)?;
        let tensor = Tensor::from_shape(&self.input_shape, &input).map_err(run)?;
        let model = self.plan.model();
        let mut per_node = vec![0.0f64; model.nodes().len()];
        for _ in 0..runs.max(1) {
            let mut state = self.plan.spawn().map_err(run)?;
            state
                .run_plan_with_eval(
                    tvec!(tensor.clone().into()),
                    |ctx, op_state, node, inputs| {
                        let start = std::time::Instant::now();
                        let out = tract_onnx::tract_core::plan::eval(ctx, op_state, node, inputs);
                        per_node[node.id] += start.elapsed().as_secs_f64();
                        out
                    },
                )
                .map_err(run)?;
            clear_upper_simd_state();
        }
        let mut nodes: Vec<NodeTime> = model
            .nodes()
            .iter()
            .map(|node| NodeTime {
                node: node.name.clone(),
                op: node.op().name().to_string(),
                ms: per_node[node.id] * 1e3 / runs.max(1) as f64,
                info: node.op().info().unwrap_or_default().join("; "),
            })
            .collect();
        nodes.sort_by(|a, b| b.ms.total_cmp(&a.ms));
        Ok(nodes)
    }
}

/// One node's share of an inference run.
#[derive(Debug, Clone)]
pub struct NodeTime {
    pub node: String,
    pub op: String,
    /// tract's description of the node; for a matrix product, its m, k, n and kernel.
    pub info: String,
    /// Mean milliseconds per run.
    pub ms: f64,
}

/// tract's AVX kernels can return with the upper halves of the YMM registers dirty; every
/// SSE instruction after that (all of baseline-x86-64 Rust, and libm's expf) then pays a
/// transition penalty. Measured here: the softmax after a tract run took 21 ms instead of ~1.
/// `vzeroupper` clears that state.
fn clear_upper_simd_state() {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        #[target_feature(enable = "avx")]
        fn zero_upper() {
            std::arch::x86_64::_mm256_zeroupper();
        }
        // SAFETY: the CPU supports AVX (checked just above).
        unsafe { zero_upper() }
    }
}

/// In place: logits [T][3][cells] → probabilities over the 3 classes of each cell.
pub fn softmax_classes(values: &mut [f32], cells: usize) {
    for frame in values.chunks_exact_mut(3 * cells) {
        let (l0, rest) = frame.split_at_mut(cells);
        let (l1, l2) = rest.split_at_mut(cells);
        for ((a, b), c) in l0.iter_mut().zip(l1.iter_mut()).zip(l2.iter_mut()) {
            let m = a.max(*b).max(*c);
            // A confident model has logit gaps of 100 and more; exp of that is a denormal,
            // which costs ~100× a normal float on x86 (measured: softmax 22 ms against 1 ms).
            // exp(-80) ≈ 1.8e-35 is still a normal f32, and as good as zero here.
            let e = |x: f32| (x - m).max(-80.0).exp();
            let (ea, eb, ec) = (e(*a), e(*b), e(*c));
            let inv = 1.0 / (ea + eb + ec);
            (*a, *b, *c) = (ea * inv, eb * inv, ec * inv);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn softmax_sums_to_one_and_keeps_order() {
        let cells = 2;
        let mut v = vec![0.0, 5.0, 1.0, -5.0, 2.0, 0.0];
        softmax_classes(&mut v, cells);
        for i in 0..cells {
            let sum = v[i] + v[cells + i] + v[2 * cells + i];
            assert!((sum - 1.0).abs() < 1e-6);
        }
        assert!(
            v[4] > v[2] && v[2] > v[0],
            "cell 0: class 2 > class 1 > class 0"
        );
        assert!((v[1] - 1.0).abs() < 1e-2, "cell 1: class 0 dominates");
    }

    #[test]
    fn missing_and_corrupt_models_name_the_file() {
        let err = Forecaster::load(
            Path::new("/nonexistent/model.onnx"),
            ForecastShape::shipped(),
        )
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
        assert!(err.contains("/nonexistent/model.onnx"), "{err}");
        let dir = std::env::temp_dir().join(format!("mate-corrupt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bad = dir.join("garbage.onnx");
        std::fs::write(&bad, b"this is not a protobuf").unwrap();
        let err = Forecaster::load(&bad, ForecastShape::shipped())
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(
            err.contains("garbage.onnx") && err.contains("[1, 10, 96, 96]"),
            "{err}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
