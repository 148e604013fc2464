//! What the camera sees of the simulated body (PHYSICS.md §6): the silhouette's centroid and
//! principal axis, pointing to the head.
//!
//! The silhouette is the body outline seen from above: each link a rectangle 2d_k × w_k,
//! neighbours joined by mitring their side edges (the inner corner at the edges' intersection,
//! the outer gap filled). The renderer draws exactly this polygon and the tracker measures the
//! moments of the polygon it finds, so simulation and measurement compare like with like.

use super::body::Body;
use super::kinematics::LinkState;
use crate::geometry::{polygon_moments, unwrap_near, Moments};
use nalgebra::Vector2;
use std::f64::consts::PI;

/// Intersection of the lines p + t u and q + s v; `None` when they are (nearly) parallel.
fn intersect(
    p: Vector2<f64>,
    u: Vector2<f64>,
    q: Vector2<f64>,
    v: Vector2<f64>,
) -> Option<Vector2<f64>> {
    let den = u.perp(&v);
    if den.abs() < 1e-9 {
        return None;
    }
    let t = (q - p).perp(&v) / den;
    Some(p + u * t)
}

/// The outline polygon, counter-clockwise: down the left (+n) side from the head, back up the
/// right side from the tail \[m\].
pub fn body_outline(body: &Body, links: &[LinkState]) -> Vec<Vector2<f64>> {
    let n = links.len();
    let mut left = Vec::with_capacity(n + 1);
    let mut right = Vec::with_capacity(n + 1);
    let hw = |k: usize| 0.5 * body.links[k].width;
    let tip = links[0].pos + body.links[0].half_length * links[0].axis;
    left.push(tip + hw(0) * links[0].normal);
    right.push(tip - hw(0) * links[0].normal);
    for k in 0..n - 1 {
        let (a, b) = (&links[k], &links[k + 1]);
        let joint = a.pos - body.links[k].half_length * a.axis;
        for (side, sign) in [(&mut left, 1.0), (&mut right, -1.0)] {
            let pa = a.pos + sign * hw(k) * a.normal;
            let pb = b.pos + sign * hw(k + 1) * b.normal;
            let corner = intersect(pa, a.axis, pb, b.axis)
                .filter(|c| (c - joint).norm() < 4.0 * (hw(k) + hw(k + 1)))
                .unwrap_or_else(|| joint + sign * 0.5 * (hw(k) * a.normal + hw(k + 1) * b.normal));
            side.push(corner);
        }
    }
    let last = &links[n - 1];
    let tail = last.pos - body.links[n - 1].half_length * last.axis;
    left.push(tail + hw(n - 1) * last.normal);
    right.push(tail - hw(n - 1) * last.normal);
    left.extend(right.into_iter().rev());
    left
}

/// The outline polygon of a simulated sample (its middle link's pose and the joint angles)
/// \[m\]: what the renderer draws and the figures outline.
pub fn sample_outline(body: &Body, s: &super::simulate::Sample) -> Vec<Vector2<f64>> {
    let mut shape = super::gait::JointState::zeros(body.n_links() - 1);
    shape.phi.clone_from(&s.phi);
    let mut links = vec![LinkState::default(); body.n_links()];
    super::kinematics::link_states(body, s.mid, s.mid_rate, &shape, &mut links);
    body_outline(body, &links)
}

/// Observed pose (x, y, θ) of the silhouette: centroid \[m\] and principal axis towards the
/// head \[rad\], θ unwrapped to be closest to `previous` when given. `None` when the outline
/// has no area (non-finite link poses).
pub fn observe(
    body: &Body,
    links: &[LinkState],
    previous: Option<f64>,
) -> Option<([f64; 3], Moments)> {
    let outline = body_outline(body, links);
    let m = polygon_moments(&outline)?;
    let mut th = m.axis_angle();
    let head_tip = links[0].pos + body.links[0].half_length * links[0].axis;
    let e = Vector2::new(th.cos(), th.sin());
    if e.dot(&(head_tip - m.centroid)) < 0.0 {
        th += PI;
    }
    if let Some(p) = previous {
        th = unwrap_near(th, p, 2.0 * PI);
    }
    Some(([m.centroid.x, m.centroid.y, th], m))
}
