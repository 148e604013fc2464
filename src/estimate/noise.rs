//! Noise of a measurement from the measurement alone: the robust spread of second
//! differences of consecutive samples (a smooth motion contributes little at video rates).
//! Plain numbers in, so that runs, metrics and the posture weights share one definition.

/// σ of white noise from its second differences v (x_{k+1} − 2x_k + x_{k−1}, variance 6σ²),
/// robustly: the median absolute deviation / 0.6745 / √6. Sorts `v`; 0 when it is empty.
pub fn second_difference_sigma(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let med = v[v.len() / 2];
    let mut d: Vec<f64> = v.iter().map(|x| (x - med).abs()).collect();
    d.sort_by(f64::total_cmp);
    d[d.len() / 2] / 0.6745 / 6f64.sqrt()
}

/// Tracking noise floor \[m\] of positions `(frame, [x, y])` in frame order: the robust spread of
/// second differences of three consecutive frames, σ ≈ MAD/0.6745/√6 per axis, both axes
/// combined.
pub fn position_noise_floor(fixes: impl Iterator<Item = (usize, [f64; 2])>) -> f64 {
    let ok: Vec<_> = fixes.collect();
    let mut dx = Vec::new();
    let mut dy = Vec::new();
    for w in ok.windows(3) {
        if w[1].0 == w[0].0 + 1 && w[2].0 == w[1].0 + 1 {
            dx.push(w[2].1[0] - 2.0 * w[1].1[0] + w[0].1[0]);
            dy.push(w[2].1[1] - 2.0 * w[1].1[1] + w[0].1[1]);
        }
    }
    (second_difference_sigma(&mut dx).powi(2) + second_difference_sigma(&mut dy).powi(2)).sqrt()
}
