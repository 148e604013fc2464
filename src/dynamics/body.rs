//! The eel's body: a planar chain of rigid links, and the model file that describes it.
//!
//! Conventions (PHYSICS.md §1): links are numbered 1..N from head to tail (index 0..N-1 here);
//! joint i sits between link i and link i+1 and its angle is φ_i = θ_{i+1} − θ_i. The pose
//! g = (x, y, θ) is that of the middle link, index (N−1)/2.

use super::error::DynError;
use serde::Deserialize;
use std::path::Path;

/// Water density ρ [kg/m³].
pub const WATER_DENSITY: f64 = 1000.0;

/// One rigid link of the chain. All values SI.
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    /// Half-length d \[m\].
    pub half_length: f64,
    /// Mass m \[kg\].
    pub mass: f64,
    /// Moment of inertia J about the link's centre [kg m²].
    pub inertia: f64,
    /// Width seen from above (the silhouette's width) \[m\].
    pub width: f64,
    /// Height (vertical extent; with the length it gives the side area for drag) \[m\].
    pub height: f64,
    /// Multiplier on the normal drag of this link (1 for the reference link) [-].
    pub drag_factor: f64,
}

impl Link {
    /// The link `f` times as long, as a uniform link is: its mass × f, its inertia about its
    /// centre × f³ (an asymmetric body's end links, a measured body).
    pub fn scale_length(&mut self, f: f64) {
        self.half_length *= f;
        self.mass *= f;
        self.inertia *= f * f * f;
    }
    /// Side area A = 2d·h \[m²\], the area that meets the flow normal to the link.
    pub fn side_area(&self) -> f64 {
        2.0 * self.half_length * self.height
    }
}

/// How the perpendicular quadratic drag of PHYSICS.md §3 is evaluated on a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DragMode {
    /// At the link centre, as the paper does: a force, no torque.
    Lumped,
    /// Integrated along the link with Gauss–Legendre quadrature: a force and a torque.
    Distributed,
    /// The paper's linear approximation (eq. 2): F = −μ v⊥ with μ fitted to the quadratic law.
    Linear,
}

/// Fluid parameters of the paper's drag model.
#[derive(Debug, Clone, PartialEq)]
pub struct Fluid {
    /// Water density ρ [kg/m³].
    pub density: f64,
    /// Normal drag coefficient μ_w = ρ A C / 2 [kg/m] of a link with the reference side area
    /// (the middle link's); every link scales it by its side area and its drag factor.
    pub mu_w: f64,
    /// Where the drag is evaluated.
    pub drag: DragMode,
    /// Gauss–Legendre points per link for `DragMode::Distributed`.
    pub quadrature_points: usize,
    /// Half-width v_max [m/s] of the speed range [−v_max, v_max] over which the linear μ is
    /// the least-squares fit of μ_w v|v| (μ = ¾ μ_w v_max).
    pub linear_speed_range: f64,
}

/// The whole chain plus its fluid. Constant during a simulation (like MuJoCo's `mjModel`).
#[derive(Debug, Clone, PartialEq)]
pub struct Body {
    pub name: String,
    pub links: Vec<Link>,
    pub fluid: Fluid,
}

impl Body {
    pub fn n_links(&self) -> usize {
        self.links.len()
    }
    pub fn n_joints(&self) -> usize {
        self.links.len() - 1
    }
    /// Index (0-based) of the middle link whose pose is g.
    pub fn middle(&self) -> usize {
        (self.links.len() - 1) / 2
    }
    pub fn total_mass(&self) -> f64 {
        self.links.iter().map(|l| l.mass).sum()
    }
    pub fn total_length(&self) -> f64 {
        self.links.iter().map(|l| 2.0 * l.half_length).sum()
    }
    /// Normal quadratic drag coefficient of link k [kg/m]: μ_w scaled by side area and drag factor.
    pub fn link_mu_w(&self, k: usize) -> f64 {
        let reference = self.links[self.middle()].side_area();
        self.fluid.mu_w * self.links[k].drag_factor * self.links[k].side_area() / reference
    }

    /// The built-in REEL II model: 5 identical links.
    ///
    /// The paper gives no dimensions or masses, so these are stated assumptions sized like the
    /// photographed robot (elliptical-cylinder links, servo inside each):
    /// - link length 2d = 0.10 m, width 0.04 m, height 0.05 m (assumption);
    /// - mass 0.157 kg = ρ·π·(w/2)·(h/2)·2d, i.e. neutrally buoyant (assumption);
    /// - inertia J = m (2d)² / 12, so Ĵ = J/(m d²) = 1/3 (paper §2, uniform rod);
    /// - μ_w = ρ A C / 2 with A = 2d·h and C = 1 (paper §2.1, eq. for μ_w; C of a bluff
    ///   cylinder in cross-flow, assumption), i.e. 2.5 kg/m;
    /// - drag at the link centre (paper §2.1: "the force ... is due only to the motion of that link").
    pub fn reel2() -> Body {
        let (d, w, h) = (0.05, 0.04, 0.05);
        let mass = WATER_DENSITY * std::f64::consts::PI * (w / 2.0) * (h / 2.0) * 2.0 * d;
        let link = Link {
            half_length: d,
            mass,
            inertia: mass * (2.0 * d) * (2.0 * d) / 12.0,
            width: w,
            height: h,
            drag_factor: 1.0,
        };
        Body {
            name: "reel2".into(),
            links: vec![link; 5],
            fluid: Fluid {
                density: WATER_DENSITY,
                mu_w: 0.5 * WATER_DENSITY * (2.0 * d * h) * 1.0,
                drag: DragMode::Lumped,
                quadrature_points: 8,
                linear_speed_range: 0.1,
            },
        }
    }

    /// Parse a model file's text; `path` is only used in messages.
    pub fn from_toml(text: &str, path: &Path) -> Result<Body, DynError> {
        Ok(Body::with_effect_tables(text, path)?.0)
    }

    /// Parse a model file's text once: the body and its `[[effect]]` tables (which
    /// `dynamics::model` turns into effects).
    pub(crate) fn with_effect_tables(
        text: &str,
        path: &Path,
    ) -> Result<(Body, Vec<toml::Table>), DynError> {
        let mut file: ModelFile = toml::from_str(text).map_err(|e| DynError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let tables = std::mem::take(&mut file.effect);
        Ok((file.into_body(path)?, tables))
    }

    /// Check every value; the message names the field.
    pub fn validate(&self, path: &Path) -> Result<(), DynError> {
        let bad = |field: String, why: &str| DynError::Invalid {
            path: path.to_path_buf(),
            field,
            message: why.to_string(),
        };
        if !(3..=crate::limits::MAX_LINKS).contains(&self.links.len()) {
            return Err(bad(
                "n_links".into(),
                &format!(
                    "needs 3 to {} links, got {}",
                    crate::limits::MAX_LINKS,
                    self.links.len()
                ),
            ));
        }
        for (k, l) in self.links.iter().enumerate() {
            let f = |name: &str| format!("link {} {name}", k + 1);
            for (name, v) in [
                ("half_length", l.half_length),
                ("mass", l.mass),
                ("inertia", l.inertia),
                ("width", l.width),
                ("height", l.height),
            ] {
                if !v.is_finite() || v <= 0.0 {
                    return Err(bad(f(name), &format!("must be a positive number, got {v}")));
                }
            }
            if !l.drag_factor.is_finite() || l.drag_factor < 0.0 {
                return Err(bad(f("drag_factor"), "must be ≥ 0"));
            }
        }
        let fl = &self.fluid;
        if !fl.density.is_finite() || fl.density <= 0.0 {
            return Err(bad("fluid.density".into(), "must be a positive number"));
        }
        if !fl.mu_w.is_finite() || fl.mu_w < 0.0 {
            return Err(bad("fluid.mu_w".into(), "must be ≥ 0"));
        }
        // μ_w = ρ A C / 2 (paper §2.1; `reel2`): the drag coefficient C it implies for the
        // reference (middle) link is O(1) for any body in water; a thousand is a unit error,
        // and would make the drag's time scale so short that the integrator runs out of steps
        // minutes later, blaming the gait.
        let area = self.links[self.middle()].side_area();
        let c = fl.mu_w / (0.5 * fl.density * area);
        if c > MAX_DRAG_COEFFICIENT {
            return Err(bad(
                "fluid.mu_w".into(),
                &format!(
                    "= {} kg/m is a drag coefficient C = 2 μ_w / (ρ A) = {c:.3e} for the middle link (side area A = {area:.4} m², ρ = {} kg/m³); a body in water has C of order 1 (the paper's μ_w = ρ A C / 2 with C = 1 is {:.3} kg/m): check the value and its unit (kg/m)",
                    fl.mu_w,
                    fl.density,
                    0.5 * fl.density * area
                ),
            ));
        }
        if !(1..=64).contains(&fl.quadrature_points) {
            return Err(bad("fluid.quadrature_points".into(), "must be 1..=64"));
        }
        if !fl.linear_speed_range.is_finite() || fl.linear_speed_range <= 0.0 {
            return Err(bad("fluid.linear_speed_range".into(), "must be > 0"));
        }
        Ok(())
    }
}

/// The largest drag coefficient C = 2 μ_w / (ρ A) a model may imply (bluff bodies: 1–2).
pub const MAX_DRAG_COEFFICIENT: f64 = 1000.0;

/// Model file (TOML). Every field is optional and falls back to `reel2`; `[[link]]` entries
/// override single links (1-based `index`, 1 = head).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ModelFile {
    name: Option<String>,
    n_links: Option<usize>,
    #[serde(default)]
    defaults: LinkSpec,
    #[serde(default)]
    link: Vec<LinkOverride>,
    #[serde(default)]
    fluid: FluidSpec,
    /// `[[effect]]` tables, turned into effects by `dynamics::model`.
    #[serde(default)]
    effect: Vec<toml::Table>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct LinkSpec {
    half_length: Option<f64>,
    mass: Option<f64>,
    inertia: Option<f64>,
    width: Option<f64>,
    height: Option<f64>,
    drag_factor: Option<f64>,
}

// `flatten` and `deny_unknown_fields` do not mix in serde, so the override repeats the fields.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LinkOverride {
    index: usize,
    half_length: Option<f64>,
    mass: Option<f64>,
    inertia: Option<f64>,
    width: Option<f64>,
    height: Option<f64>,
    drag_factor: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct FluidSpec {
    density: Option<f64>,
    mu_w: Option<f64>,
    drag: Option<DragMode>,
    quadrature_points: Option<usize>,
    linear_speed_range: Option<f64>,
}

fn apply(link: &mut Link, s: &LinkSpec) -> bool {
    let mut inertia_given = false;
    if let Some(v) = s.half_length {
        link.half_length = v;
    }
    if let Some(v) = s.mass {
        link.mass = v;
    }
    if let Some(v) = s.width {
        link.width = v;
    }
    if let Some(v) = s.height {
        link.height = v;
    }
    if let Some(v) = s.drag_factor {
        link.drag_factor = v;
    }
    if let Some(v) = s.inertia {
        link.inertia = v;
        inertia_given = true;
    }
    inertia_given
}

impl ModelFile {
    fn into_body(self, path: &Path) -> Result<Body, DynError> {
        let base = Body::reel2();
        let n = self.n_links.unwrap_or(base.links.len());
        if !(3..=crate::limits::MAX_LINKS).contains(&n) {
            return Err(DynError::Invalid {
                path: path.to_path_buf(),
                field: "n_links".into(),
                message: format!("needs 3 to {} links, got {n}", crate::limits::MAX_LINKS),
            });
        }
        let mut proto = base.links[0].clone();
        let inertia_default = apply(&mut proto, &self.defaults);
        let mut links = Vec::with_capacity(n);
        let mut inertia_given = vec![inertia_default; n];
        for _ in 0..n {
            links.push(proto.clone());
        }
        let mut seen = vec![false; n];
        for o in &self.link {
            if o.index >= 1 && o.index <= n && std::mem::replace(&mut seen[o.index - 1], true) {
                return Err(DynError::Invalid {
                    path: path.to_path_buf(),
                    field: "link.index".into(),
                    message: format!(
                        "link {} is given twice; merge its [[link]] tables into one",
                        o.index
                    ),
                });
            }
            if o.index == 0 || o.index > n {
                return Err(DynError::Invalid {
                    path: path.to_path_buf(),
                    field: "link.index".into(),
                    message: format!("{} is outside 1..={n} (1 is the head)", o.index),
                });
            }
            let spec = LinkSpec {
                half_length: o.half_length,
                mass: o.mass,
                inertia: o.inertia,
                width: o.width,
                height: o.height,
                drag_factor: o.drag_factor,
            };
            if apply(&mut links[o.index - 1], &spec) {
                inertia_given[o.index - 1] = true;
            }
        }
        for (l, given) in links.iter_mut().zip(inertia_given) {
            if !given {
                l.inertia = l.mass * (2.0 * l.half_length).powi(2) / 12.0;
            }
        }
        let f = &self.fluid;
        let mut fluid = base.fluid.clone();
        if let Some(v) = f.density {
            fluid.density = v;
        }
        if let Some(v) = f.mu_w {
            fluid.mu_w = v;
        }
        if let Some(v) = f.drag {
            fluid.drag = v;
        }
        if let Some(v) = f.quadrature_points {
            fluid.quadrature_points = v;
        }
        if let Some(v) = f.linear_speed_range {
            fluid.linear_speed_range = v;
        }

        let body = Body {
            name: self.name.unwrap_or_else(|| {
                path.file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "model".into())
            }),
            links,
            fluid,
        };
        body.validate(path)?;
        Ok(body)
    }
}

/// Where a model came from, for provenance.
pub fn model_label(path: Option<&Path>) -> String {
    path.map(|p| p.display().to_string())
        .unwrap_or_else(|| "built-in reel2".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reel2_is_valid_and_neutrally_buoyant() {
        let b = Body::reel2();
        b.validate(Path::new("reel2")).unwrap();
        let l = &b.links[0];
        let jhat = l.inertia / (l.mass * l.half_length * l.half_length);
        assert!((jhat - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(b.middle(), 2);
    }

    #[test]
    fn overrides_apply_per_link() {
        let text = r#"
            [defaults]
            mass = 0.2
            [[link]]
            index = 1
            half_length = 0.075
            drag_factor = 1.5
        "#;
        let b = Body::from_toml(text, Path::new("m.toml")).unwrap();
        assert_eq!(b.links[0].half_length, 0.075);
        assert_eq!(b.links[1].mass, 0.2);
        let expect = 0.2 * 0.15f64.powi(2) / 12.0;
        assert!((b.links[0].inertia - expect).abs() < 1e-15);
        assert!(b.link_mu_w(0) > b.link_mu_w(2) * 2.2);
    }

    #[test]
    fn negative_mass_names_the_field() {
        let e = Body::from_toml("[defaults]\nmass = -1.0\n", Path::new("bad.toml")).unwrap_err();
        let s = e.to_string();
        assert!(s.contains("bad.toml") && s.contains("mass"), "{s}");
    }

    #[test]
    fn too_few_links_and_unknown_keys_are_refused() {
        let e = Body::from_toml("n_links = 2\n", Path::new("m.toml")).unwrap_err();
        assert!(e.to_string().contains("n_links"));
        let e = Body::from_toml("masss = 1.0\n", Path::new("m.toml")).unwrap_err();
        assert!(e.to_string().contains("masss"), "{e}");
    }
}
