//! Exact Euclidean distance transforms and the signed distance field D^t = SDF(B^t) (paper
//! eq. 2). Felzenszwalb & Huttenlocher, "Distance Transforms of Sampled Functions" (2012):
//! a 1-D pass per column (for a binary image, the distance to the nearest seed in the column,
//! two sweeps), then per row the lower envelope of the parabolas (c − c')² + g(c')², both
//! linear in the number of cells and exact (squared distances are whole numbers of cells²).
//!
//! Signed field, in metres: D = (d_out − d_in) · resolution, where d_out is the distance from
//! a cell centre to the nearest occupied cell centre (0 on occupied cells) and d_in the
//! distance to the nearest free cell centre (0 on free cells). A free cell next to an obstacle
//! has D = +1 cell and an occupied cell on its border −1 cell, so the zero crossing of the
//! bilinearly interpolated field lies on the obstacle's edge, halfway between the two centres.

/// Stand-in for "no seed anywhere" in a signed field, metres: a B with no occupied cell gives
/// D = +NO_OBSTACLE everywhere, one with no free cell D = −NO_OBSTACLE. Finite so that
/// arithmetic on D (interpolation, differences) never produces NaN.
pub const NO_OBSTACLE: f32 = 1.0e6;

/// Reusable buffers for the transforms (no allocation once sized).
#[derive(Clone, Debug, Default)]
pub struct DistanceTransform {
    f: Vec<f32>,
    h: Vec<f32>,
    half_inv: Vec<f32>,
    v: Vec<u32>,
    hv: Vec<f32>,
    z: Vec<f32>,
    inside: Vec<f32>,
}

/// Which cells of a mask are the seeds the distance is measured to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Seeds {
    /// Cells with a non-zero value (distance to the occupied set).
    Nonzero,
    /// Cells equal to zero (distance to the free set).
    Zero,
}

impl DistanceTransform {
    pub fn new() -> Self {
        Self::default()
    }

    /// Squared Euclidean distance, in cells², from every cell of a `rows` × `cols` row-major
    /// `mask` to the nearest seed; `f32::INFINITY` where there is no seed at all.
    pub fn squared(
        &mut self,
        rows: usize,
        cols: usize,
        mask: &[u8],
        seeds: Seeds,
        out: &mut [f32],
    ) {
        self.squared_rows(rows, cols, mask, seeds, 0..rows, out);
    }

    /// [`DistanceTransform::squared`] for the rows in `keep` only (exact there, the other rows
    /// hold intermediate values): a window whose margin only supplies seeds skips its row pass.
    pub fn squared_rows(
        &mut self,
        rows: usize,
        cols: usize,
        mask: &[u8],
        seeds: Seeds,
        keep: std::ops::Range<usize>,
        out: &mut [f32],
    ) {
        assert_eq!(mask.len(), rows * cols, "mask is not rows × cols");
        assert_eq!(out.len(), rows * cols, "output is not rows × cols");
        if rows == 0 || cols == 0 {
            return;
        }
        // Pass 1, columns: g(r, c) = distance to the nearest seed in column c, one forward and
        // one backward sweep over whole rows (contiguous, so it vectorises).
        match seeds {
            Seeds::Nonzero => column_pass::<true>(rows, cols, mask, out),
            Seeds::Zero => column_pass::<false>(rows, cols, mask, out),
        }
        // Pass 2, rows: lower envelope of parabolas rooted at the finite g².
        if self.half_inv.len() != cols {
            self.half_inv = (0..cols)
                .map(|d| if d == 0 { 0.0 } else { 0.5 / d as f32 })
                .collect();
        }
        let mut env = Envelope {
            f: &mut self.f,
            h: &mut self.h,
            half_inv: &self.half_inv,
            v: &mut self.v,
            hv: &mut self.hv,
            z: &mut self.z,
        };
        env.f.resize(cols, 0.0);
        env.h.resize(cols, 0.0);
        env.v.resize(cols, 0);
        env.hv.resize(cols, 0.0);
        env.z.resize(cols + 1, 0.0);
        let keep = keep.start.min(rows)..keep.end.min(rows);
        for row in out[keep.start * cols..keep.end * cols].chunks_exact_mut(cols) {
            // A row of zeros (all seeds: most rows of the inside transform) is its own answer.
            if row.iter().fold(0u32, |a, &x| a | x.to_bits()) == 0 {
                continue;
            }
            env.f.copy_from_slice(row);
            env.row(row);
        }
    }

    /// The signed distance field of an occupancy mask (non-zero = occupied), metres:
    /// D = (d_out − d_in) · resolution (module docs), ±[`NO_OBSTACLE`] when one of the two sets
    /// is empty.
    pub fn signed(
        &mut self,
        rows: usize,
        cols: usize,
        occupied: &[u8],
        resolution: f32,
        out: &mut [f32],
    ) {
        self.squared(rows, cols, occupied, Seeds::Nonzero, out);
        let mut inside = std::mem::take(&mut self.inside);
        inside.resize(rows * cols, 0.0);
        self.squared(rows, cols, occupied, Seeds::Zero, &mut inside);
        // One of the two is 0 on every cell, so this is +d_out on free and −d_in on occupied cells.
        for (d, &din) in out.iter_mut().zip(&inside) {
            *d = (d.sqrt() * resolution - din.sqrt() * resolution).clamp(-NO_OBSTACLE, NO_OBSTACLE);
        }
        self.inside = inside;
    }
}

/// Pass 1 for seeds `mask != 0` (NONZERO) or `mask == 0`: g², f32::INFINITY without a seed.
/// Branch-free so that it vectorises: "no seed yet" is the finite BIG (BIG + 1 = BIG, 0 · BIG =
/// 0), whose square overflows to +∞.
fn column_pass<const NONZERO: bool>(rows: usize, cols: usize, mask: &[u8], out: &mut [f32]) {
    const BIG: f32 = f32::MAX / 4.0;
    // 1.0 where the cell is not a seed, 0.0 where it is.
    let not_seed = |m: u8| ((m != 0) != NONZERO) as u8 as f32;
    for (o, &m) in out[..cols].iter_mut().zip(&mask[..cols]) {
        *o = BIG * not_seed(m);
    }
    for r in 1..rows {
        let (done, rest) = out.split_at_mut(r * cols);
        let (prev, cur, m) = (
            &done[(r - 1) * cols..],
            &mut rest[..cols],
            &mask[r * cols..(r + 1) * cols],
        );
        for ((o, &p), &m) in cur.iter_mut().zip(prev).zip(m) {
            *o = (p + 1.0) * not_seed(m);
        }
    }
    for r in (0..rows - 1).rev() {
        let (head, tail) = out.split_at_mut((r + 1) * cols);
        for (o, &n) in head[r * cols..].iter_mut().zip(&tail[..cols]) {
            *o = o.min(n + 1.0);
        }
    }
    for o in out.iter_mut() {
        *o *= *o;
    }
}

/// The row pass's buffers: f (the row's g²), h = f(p) + p², half_inv(d) = 1 / 2d, and the
/// envelope: roots v, their h, and the boundaries z between consecutive parabolas.
struct Envelope<'a> {
    f: &'a mut Vec<f32>,
    h: &'a mut Vec<f32>,
    half_inv: &'a [f32],
    v: &'a mut Vec<u32>,
    hv: &'a mut Vec<f32>,
    z: &'a mut Vec<f32>,
}

impl Envelope<'_> {
    /// d(q) = min_p (q − p)² + f(p) over the finite f(p), written to `out` (INFINITY if none).
    ///
    /// A cell with f = 0 is its own minimum and bounds its neighbours': no parabola beyond the
    /// nearest zero on either side can win. So the row is cut at its zeros and the envelope
    /// built per run of non-zero cells, from the parabolas between the zeros that enclose it.
    /// Still linear, and a row that is mostly zeros (the inside transform) costs almost nothing.
    ///
    /// Exactness in f32: h and the numerators are whole numbers below 2²⁴, so exact; an
    /// intersection is a fraction with denominator ≤ 2n, within an ulp of its true value, and
    /// two different such fractions in [0, n) are further apart than that unless equal, so each
    /// cell picks a parabola of minimal value (tests: equal to brute force).
    fn row(&mut self, out: &mut [f32]) {
        let n = self.f.len();
        let mut q = 0;
        while q < n {
            // Zeros are their own answer (`out` already holds them: it is the row itself).
            let Some(start) = self.f[q..].iter().position(|&x| x != 0.0).map(|i| q + i) else {
                break;
            };
            let end = self.f[start..]
                .iter()
                .position(|&x| x == 0.0)
                .map_or(n, |i| start + i);
            // Run [start, end); its enclosing zeros (if any) are start − 1 and end.
            let lo = start.saturating_sub(1);
            let hi = if end < n { end + 1 } else { n };
            self.range(lo, hi, start, end, out);
            q = end;
        }
    }

    /// Lower envelope of the finite parabolas rooted in [lo, hi), evaluated on [from, to).
    #[inline(always)]
    fn range(&mut self, lo: usize, hi: usize, from: usize, to: usize, out: &mut [f32]) {
        let (f, h, half_inv) = (&self.f[..], &mut self.h[..], self.half_inv);
        let (v, hv, z) = (&mut self.v[..], &mut self.hv[..], &mut self.z[..]);
        let Some(first) = (lo..hi).find(|&p| f[p].is_finite()) else {
            out[from..to].fill(f32::INFINITY);
            return;
        };
        for p in first..hi {
            h[p] = f[p] + (p * p) as f32;
        }
        let mut k = 0usize;
        v[0] = first as u32;
        hv[0] = h[first];
        z[0] = f32::NEG_INFINITY;
        z[1] = f32::INFINITY;
        for q in first + 1..hi {
            let hq = h[q];
            if hq == f32::INFINITY {
                continue;
            }
            let mut s;
            loop {
                s = (hq - hv[k]) * half_inv[q - v[k] as usize];
                if s > z[k] || k == 0 {
                    break;
                }
                k -= 1;
            }
            k += 1;
            v[k] = q as u32;
            hv[k] = hq;
            z[k] = s;
            z[k + 1] = f32::INFINITY;
        }
        let mut j = 0usize;
        for (q, o) in out.iter_mut().enumerate().take(to).skip(from) {
            let qf = q as f32;
            while z[j + 1] < qf {
                j += 1;
            }
            // (q − p)² + f(p) = h(p) + q² − 2qp, every term a whole number below 2²⁴.
            let p = v[j] as f32;
            *o = hv[j] + qf * (qf - 2.0 * p);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The minimum over every seed of the squared distance: a scan over all seeds when they are
    /// few, else over offsets in order of increasing distance until the first seed.
    fn brute(rows: usize, cols: usize, mask: &[u8], seeds: Seeds) -> Vec<f32> {
        let is_seed = |i: usize| (mask[i] != 0) == (seeds == Seeds::Nonzero);
        let seed: Vec<(i64, i64)> = (0..rows * cols)
            .filter(|&i| is_seed(i))
            .map(|i| ((i / cols) as i64, (i % cols) as i64))
            .collect();
        let (rr, cc) = (rows as i64, cols as i64);
        let mut offsets: Vec<(i64, i64)> = (-rr + 1..rr)
            .flat_map(|a| (-cc + 1..cc).map(move |b| (a, b)))
            .collect();
        offsets.sort_by_key(|&(a, b)| a * a + b * b);
        (0..rows * cols)
            .map(|i| {
                let (r, c) = ((i / cols) as i64, (i % cols) as i64);
                if seed.len() < 300 {
                    return seed
                        .iter()
                        .map(|&(a, b)| ((a - r).pow(2) + (b - c).pow(2)) as f32)
                        .fold(f32::INFINITY, f32::min);
                }
                offsets
                    .iter()
                    .find(|&&(a, b)| {
                        let (y, x) = (r + a, c + b);
                        y >= 0 && x >= 0 && y < rr && x < cc && is_seed((y * cc + x) as usize)
                    })
                    .map_or(f32::INFINITY, |&(a, b)| (a * a + b * b) as f32)
            })
            .collect()
    }

    #[test]
    fn squared_equals_brute_force_on_random_grids() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut edt = DistanceTransform::new();
        for case in 0..300 {
            let (rows, cols) = if case < 280 {
                (rng.random_range(1..24), rng.random_range(1..24))
            } else {
                (96, 96)
            };
            let density = [0.0, 0.002, 0.02, 0.1, 0.5, 0.9, 1.0][case % 7];
            let mask: Vec<u8> = (0..rows * cols)
                .map(|_| rng.random_bool(density) as u8)
                .collect();
            for seeds in [Seeds::Nonzero, Seeds::Zero] {
                let mut out = vec![0f32; rows * cols];
                edt.squared(rows, cols, &mask, seeds, &mut out);
                assert_eq!(
                    out,
                    brute(rows, cols, &mask, seeds),
                    "case {case} {rows}x{cols} {seeds:?}"
                );
            }
        }
    }

    #[test]
    fn signed_field_is_outside_minus_inside_in_metres() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut edt = DistanceTransform::new();
        for case in 0..60 {
            let (rows, cols) = (rng.random_range(1..30), rng.random_range(1..30));
            let density = [0.0, 0.05, 0.3, 0.8, 1.0][case % 5];
            let mask: Vec<u8> = (0..rows * cols)
                .map(|_| rng.random_bool(density) as u8)
                .collect();
            let mut d = vec![0f32; rows * cols];
            edt.signed(rows, cols, &mask, 0.5, &mut d);
            let (o, i) = (
                brute(rows, cols, &mask, Seeds::Nonzero),
                brute(rows, cols, &mask, Seeds::Zero),
            );
            for k in 0..rows * cols {
                let expect = if mask[k] != 0 {
                    -(i[k].sqrt() * 0.5).min(NO_OBSTACLE)
                } else {
                    (o[k].sqrt() * 0.5).min(NO_OBSTACLE)
                };
                assert_eq!(d[k], expect, "case {case} cell {k}");
            }
        }
        // A single obstacle: +½ m on its 4-neighbours at 0.5 m/cell, −½ m on itself.
        let mut mask = vec![0u8; 25];
        mask[12] = 1;
        let mut d = vec![0f32; 25];
        edt.signed(5, 5, &mask, 0.5, &mut d);
        assert_eq!(
            (d[12], d[7], d[13], d[0]),
            (-0.5, 0.5, 0.5, 0.5 * 8f32.sqrt())
        );
        edt.signed(5, 5, &[0u8; 25], 0.5, &mut d);
        assert!(d.iter().all(|&x| x == NO_OBSTACLE));
    }
}
