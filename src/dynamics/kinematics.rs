//! Forward kinematics of the chain: link poses, velocities and the split of link accelerations
//! into the part linear in g̈ and the rest.
//!
//! Link k's axis e_k = (cos θ_k, sin θ_k) points from its tail end to its head end; its normal
//! is n_k = e_k^⊥ = (−sin θ_k, cos θ_k). Neighbours share a joint point:
//! c_k − d_k e_k = c_{k+1} + d_{k+1} e_{k+1}.

use super::body::Body;
use super::gait::JointState;
use nalgebra::Vector2;

/// 90° counter-clockwise rotation.
#[inline]
pub fn perp(v: Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-v.y, v.x)
}

/// State of one link, world frame, about its centre.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LinkState {
    /// Absolute angle θ_k \[rad\].
    pub theta: f64,
    /// Angular rate ω_k [rad/s].
    pub omega: f64,
    /// Centre c_k \[m\].
    pub pos: Vector2<f64>,
    /// Centre velocity ċ_k [m/s].
    pub vel: Vector2<f64>,
    /// Unit axis e_k (towards the head end).
    pub axis: Vector2<f64>,
    /// Unit normal n_k = e_k^⊥.
    pub normal: Vector2<f64>,
    /// p_k = (c_k − c_m)^⊥: the column of ∂ċ_k/∂θ̇ (the rigid-body Jacobian).
    pub lever: Vector2<f64>,
    /// Part of c̈_k that does not depend on g̈ [m/s²].
    pub acc_bias: Vector2<f64>,
    /// Part of α_k that does not depend on θ̈ (the joint accelerations) [rad/s²].
    pub alpha_bias: f64,
    /// Part of ċ_k due to shape change only (ċ_k − ċ_m − p_k θ̇) [m/s].
    pub vel_shape: Vector2<f64>,
    /// Part of ω_k due to shape change only [rad/s].
    pub omega_shape: f64,
}

/// Fill `out` (one entry per link) from the pose g = (x, y, θ), its rate ġ and the shape.
pub fn link_states(
    body: &Body,
    g: [f64; 3],
    dg: [f64; 3],
    shape: &JointState,
    out: &mut [LinkState],
) {
    let n = body.n_links();
    let m = body.middle();
    debug_assert_eq!(out.len(), n);
    // Angles, rates and shape-only accelerations, outwards from the middle link.
    out[m].theta = g[2];
    out[m].omega_shape = 0.0;
    out[m].alpha_bias = 0.0;
    for k in m + 1..n {
        let j = k - 1;
        out[k].theta = out[k - 1].theta + shape.phi[j];
        out[k].omega_shape = out[k - 1].omega_shape + shape.dphi[j];
        out[k].alpha_bias = out[k - 1].alpha_bias + shape.ddphi[j];
    }
    for k in (0..m).rev() {
        out[k].theta = out[k + 1].theta - shape.phi[k];
        out[k].omega_shape = out[k + 1].omega_shape - shape.dphi[k];
        out[k].alpha_bias = out[k + 1].alpha_bias - shape.ddphi[k];
    }
    for (k, s) in out.iter_mut().enumerate() {
        let (sn, cs) = s.theta.sin_cos();
        s.axis = Vector2::new(cs, sn);
        s.normal = Vector2::new(-sn, cs);
        s.omega = dg[2] + s.omega_shape;
        let _ = k;
    }
    // Positions and velocities. Each half-link contributes ±d e; its rate ±d ω e^⊥ and its
    // acceleration ±d (α e^⊥ − ω² e), of which d θ̈ e^⊥ goes to the lever p_k.
    let half = |s: &LinkState, d: f64| {
        (
            d * s.axis,
            d * s.omega_shape * s.normal,
            d * (s.alpha_bias * s.normal - s.omega * s.omega * s.axis),
        )
    };
    out[m].pos = Vector2::new(g[0], g[1]);
    out[m].vel_shape = Vector2::zeros();
    out[m].acc_bias = Vector2::zeros();
    for k in m + 1..n {
        let (p0, v0, a0) = half(&out[k - 1], body.links[k - 1].half_length);
        let (p1, v1, a1) = half(&out[k], body.links[k].half_length);
        out[k].pos = out[k - 1].pos - p0 - p1;
        out[k].vel_shape = out[k - 1].vel_shape - v0 - v1;
        out[k].acc_bias = out[k - 1].acc_bias - a0 - a1;
    }
    for k in (0..m).rev() {
        let (p0, v0, a0) = half(&out[k + 1], body.links[k + 1].half_length);
        let (p1, v1, a1) = half(&out[k], body.links[k].half_length);
        out[k].pos = out[k + 1].pos + p0 + p1;
        out[k].vel_shape = out[k + 1].vel_shape + v0 + v1;
        out[k].acc_bias = out[k + 1].acc_bias + a0 + a1;
    }
    let cm = out[m].pos;
    let vm = Vector2::new(dg[0], dg[1]);
    for s in out.iter_mut() {
        s.lever = perp(s.pos - cm);
        s.vel = vm + s.lever * dg[2] + s.vel_shape;
    }
}

/// The joint points from head tip to tail tip (N+1 points) \[m\].
pub fn joint_points(body: &Body, links: &[LinkState]) -> Vec<Vector2<f64>> {
    let mut pts = Vec::with_capacity(links.len() + 1);
    pts.push(links[0].pos + body.links[0].half_length * links[0].axis);
    for (k, s) in links.iter().enumerate() {
        pts.push(s.pos - body.links[k].half_length * s.axis);
    }
    pts
}
