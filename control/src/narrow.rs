//! Exact f64 narrow phase for the shape pairs a robot made of capsules meets most: capsule or
//! sphere against capsule, sphere or box. Capsules and spheres are segments (a sphere is a
//! segment of length zero) swept by a radius, so every supported pair reduces to the distance
//! between two *cores*: segment–segment or segment–box. Pairs outside this set (box–box,
//! cylinders, convex hulls) return `None` and go to parry3d's GJK/EPA; a robot hull first
//! tests its enclosing capsule ([`enclosing_capsule`]) here, so parry only sees the pairs
//! where that capsule meets the other shape.
//!
//! These are 10–30× cheaper than parry's generic queries for the same pairs (no GJK
//! iterations, no f32 round trip) and exact up to f64 rounding.

use astra_robots::Geometry;
use nalgebra::{IsometryMatrix3, Point3, Vector3};

/// A shape in its own frame, as the fast paths see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Prim {
    /// Segment from `-half·z` to `+half·z` swept by `radius` (a sphere when `half == 0`).
    Swept { half: f64, radius: f64 },
    /// Box with half extents.
    Box { half: Vector3<f64> },
    /// Anything else: parry decides.
    Other,
}

impl Prim {
    pub(crate) fn of(geometry: &Geometry) -> Self {
        match geometry {
            Geometry::Capsule { radius, length } => Prim::Swept {
                half: length / 2.0,
                radius: *radius,
            },
            Geometry::Sphere { radius } => Prim::Swept {
                half: 0.0,
                radius: *radius,
            },
            Geometry::Box { size } => Prim::Box { half: size / 2.0 },
            _ => Prim::Other,
        }
    }

    /// The shape placed at `x` (the shape frame in the world).
    pub(crate) fn place(&self, x: &IsometryMatrix3<f64>) -> Placed {
        match *self {
            Prim::Swept { half, radius } => {
                let c = x.translation.vector;
                let a = x.rotation.matrix().column(2) * half;
                Placed::Swept {
                    p: c - a,
                    q: c + a,
                    radius,
                }
            }
            Prim::Box { half } => Placed::Box {
                inv: x.inverse(),
                half,
            },
            Prim::Other => Placed::Other,
        }
    }
}

/// A primitive in world coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Placed {
    /// Core segment `p`–`q` and radius.
    Swept {
        p: Vector3<f64>,
        q: Vector3<f64>,
        radius: f64,
    },
    /// The world-to-box transform and the half extents.
    Box {
        inv: IsometryMatrix3<f64>,
        half: Vector3<f64>,
    },
    /// Unsupported by the fast paths.
    Other,
}

/// The closest points of two cores and the radii that sweep them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Core {
    /// Squared distance between the cores.
    pub dist2: f64,
    /// Closest point on the first core (world).
    pub pa: Vector3<f64>,
    /// Closest point on the second core (world).
    pub pb: Vector3<f64>,
    /// Sum of the sweeping radii.
    pub radius: f64,
    /// Radius of the first shape.
    pub ra: f64,
}

impl Core {
    /// Whether the shapes overlap (touching counts).
    pub(crate) fn intersecting(&self) -> bool {
        self.dist2 <= self.radius * self.radius
    }
}

/// The cores' closest points of two placed primitives, or `None` when no fast path exists.
pub(crate) fn core(a: &Placed, b: &Placed) -> Option<Core> {
    match (a, b) {
        (
            Placed::Swept {
                p: p1,
                q: q1,
                radius: r1,
            },
            Placed::Swept {
                p: p2,
                q: q2,
                radius: r2,
            },
        ) => {
            let (c1, c2) = segment_segment(p1, q1, p2, q2);
            Some(Core {
                dist2: (c2 - c1).norm_squared(),
                pa: c1,
                pb: c2,
                radius: r1 + r2,
                ra: *r1,
            })
        }
        (Placed::Swept { p, q, radius }, Placed::Box { inv, half }) => {
            let lp = inv.transform_point(&Point3::from(*p)).coords;
            let lq = inv.transform_point(&Point3::from(*q)).coords;
            let (t, on_box) = segment_box(&lp, &lq, half);
            let on_seg = lp + (lq - lp) * t;
            Some(Core {
                dist2: (on_box - on_seg).norm_squared(),
                pa: p + (q - p) * t,
                pb: inv.inverse_transform_point(&Point3::from(on_box)).coords,
                radius: *radius,
                ra: *radius,
            })
        }
        (Placed::Box { .. }, Placed::Swept { .. }) => core(b, a).map(|c| Core {
            dist2: c.dist2,
            pa: c.pb,
            pb: c.pa,
            radius: c.radius,
            ra: 0.0,
        }),
        _ => None,
    }
}

/// The parameter `t ∈ [0, 1]` of the point of segment `p + t (q − p)` closest to the box
/// `[−half, half]` (box frame), and the closest point of the box.
///
/// The squared distance `f(t) = Σ_k max(0, |p_k(t)| − h_k)²` is convex and piecewise quadratic
/// in `t`, with breaks where a coordinate crosses a face plane; `f'` is piecewise linear and
/// non-decreasing, so its root is found exactly on the piece where it changes sign.
pub(crate) fn segment_box(
    p: &Vector3<f64>,
    q: &Vector3<f64>,
    half: &Vector3<f64>,
) -> (f64, Vector3<f64>) {
    let d = q - p;
    let slope = |t: f64| -> f64 {
        let mut s = 0.0;
        for k in 0..3 {
            let x = p[k] + t * d[k];
            let excess = if x > half[k] {
                x - half[k]
            } else if x < -half[k] {
                x + half[k]
            } else {
                0.0
            };
            s += d[k] * excess;
        }
        s
    };
    let f0 = slope(0.0);
    let t = if f0 >= 0.0 {
        0.0
    } else {
        let f1 = slope(1.0);
        if f1 <= 0.0 {
            1.0
        } else {
            let mut breaks = [1.0f64; 7];
            let mut n = 0;
            for k in 0..3 {
                if d[k] != 0.0 {
                    for plane in [-half[k], half[k]] {
                        let t = (plane - p[k]) / d[k];
                        if t > 0.0 && t < 1.0 {
                            breaks[n] = t;
                            n += 1;
                        }
                    }
                }
            }
            breaks[..n].sort_unstable_by(f64::total_cmp);
            let (mut lo, mut f_lo) = (0.0, f0);
            let mut root = 1.0;
            for &b in &breaks[..=n] {
                let f_b = if b == 1.0 { f1 } else { slope(b) };
                if f_b >= 0.0 {
                    root = lo - f_lo * (b - lo) / (f_b - f_lo);
                    break;
                }
                lo = b;
                f_lo = f_b;
            }
            root
        }
    };
    let x = p + d * t;
    (t, x.inf(half).sup(&-half))
}

/// Closest points of segments `p1q1` and `p2q2` (Ericson, Real-Time Collision Detection
/// §5.1.9), degenerate segments included.
pub(crate) fn segment_segment(
    p1: &Vector3<f64>,
    q1: &Vector3<f64>,
    p2: &Vector3<f64>,
    q2: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    const EPS: f64 = 1e-18;
    let d1 = q1 - p1;
    let d2 = q2 - p2;
    let r = p1 - p2;
    let a = d1.norm_squared();
    let e = d2.norm_squared();
    let f = d2.dot(&r);
    let (s, t);
    if a <= EPS && e <= EPS {
        s = 0.0;
        t = 0.0;
    } else if a <= EPS {
        s = 0.0;
        t = (f / e).clamp(0.0, 1.0);
    } else {
        let c = d1.dot(&r);
        if e <= EPS {
            t = 0.0;
            s = (-c / a).clamp(0.0, 1.0);
        } else {
            let b = d1.dot(&d2);
            let denom = a * e - b * b;
            let s0 = if denom > EPS * a * e {
                ((b * f - c * e) / denom).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let t0 = (b * s0 + f) / e;
            if t0 < 0.0 {
                t = 0.0;
                s = (-c / a).clamp(0.0, 1.0);
            } else if t0 > 1.0 {
                t = 1.0;
                s = ((b - c) / a).clamp(0.0, 1.0);
            } else {
                t = t0;
                s = s0;
            }
        }
    }
    (p1 + d1 * s, p2 + d2 * t)
}

/// A capsule that contains every one of `points`: core segment `a`–`b` and radius, in the
/// points' frame. The axis is the best of the points' principal axes (the smallest capsule;
/// the ball about the points' mean where no axis beats it),
/// the core line through the centre of a near-minimal circle about the points projected
/// across it (Bădoiu-Clarkson iterations), the radius the farthest point's distance from that
/// line, and the core as short as the points allow: a point at axial `t` and distance `ρ` from
/// the line is inside while `t` is within `√(r² − ρ²)` of the core. `None` of no points or
/// non-finite ones. The cheap conservative bound the collision checker tests before parry's
/// GJK on a hull (a rounded hull is inside the capsule grown by its border).
pub(crate) fn enclosing_capsule(
    points: &[Point3<f64>],
) -> Option<(Vector3<f64>, Vector3<f64>, f64)> {
    let (a, b, r) = fitted_capsule(points)?;
    // Rounding: the farthest point's distance from the core, measured, plus 10 µm (the hulls
    // parry builds are in f32).
    let reach = points
        .iter()
        .map(|p| {
            let (on, _) = segment_segment(&a, &b, &p.coords, &p.coords);
            (p.coords - on).norm()
        })
        .fold(r, f64::max);
    Some((a, b, reach + 1e-5))
}

/// [`enclosing_capsule`] as constructed, before its radius is measured and padded: it holds
/// every point by construction (tested).
fn fitted_capsule(points: &[Point3<f64>]) -> Option<(Vector3<f64>, Vector3<f64>, f64)> {
    if points.is_empty()
        || points
            .iter()
            .any(|p| !p.coords.iter().all(|c| c.is_finite()))
    {
        return None;
    }
    let (mean, cov) = astra_robots::geometry::mean_and_covariance(points);
    let eig = cov.symmetric_eigen();
    // The ball about the mean is a capsule too: the bound never gets worse than the sphere's.
    let ball = points
        .iter()
        .map(|p| (p.coords - mean).norm())
        .fold(0.0, f64::max);
    let mut best = Some((
        4.0 / 3.0 * std::f64::consts::PI * ball.powi(3),
        (mean, mean, ball),
    ));
    for k in 0..3 {
        let axis = eig.eigenvectors.column(k).normalize();
        if !axis.iter().all(|c| c.is_finite()) {
            continue;
        }
        let across = |p: &Vector3<f64>| p - axis * axis.dot(p);
        // Centre of the projections: start at the mean, move toward the farthest point by
        // 1/(i+2) (Bădoiu-Clarkson: a (1 + 1/√iterations) approximation of the smallest
        // circle, at worst 7 % wide after 200; the few hulls of a robot cost well under a
        // millisecond a checker). Only how tight the bound is depends on it: the radius is
        // measured from wherever it ends.
        let mut c = across(&mean);
        for i in 0..200 {
            let far = points
                .iter()
                .map(|p| across(&p.coords))
                .max_by(|x, y| (x - c).norm_squared().total_cmp(&(y - c).norm_squared()))?;
            c += (far - c) / (i as f64 + 2.0);
        }
        let r = points
            .iter()
            .map(|p| (across(&p.coords) - c).norm())
            .fold(0.0, f64::max);
        let (mut t0, mut t1) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in points {
            let t = axis.dot(&p.coords);
            let rho = (across(&p.coords) - c).norm();
            let slack = (r * r - rho * rho).max(0.0).sqrt();
            t0 = t0.min(t + slack);
            t1 = t1.max(t - slack);
        }
        if t0 > t1 {
            // Shorter than its radius: every point is within reach of the middle.
            let m = 0.5 * (t0 + t1);
            (t0, t1) = (m, m);
        }
        let length = t1 - t0;
        let volume = std::f64::consts::PI * r * r * (length + 4.0 * r / 3.0);
        if best.as_ref().is_none_or(|(v, _)| volume < *v) {
            best = Some((volume, (c + axis * t0, c + axis * t1, r)));
        }
    }
    best.map(|(_, capsule)| capsule)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngSeed};

    fn config(cases: u32, seed: u64) -> Config {
        Config {
            cases,
            rng_seed: RngSeed::Fixed(seed),
            failure_persistence: None,
            ..Config::default()
        }
    }

    fn pose(t: [f64; 3], r: [f64; 3]) -> IsometryMatrix3<f64> {
        let rot = UnitQuaternion::from_scaled_axis(Vector3::from(r));
        IsometryMatrix3::from_parts(
            Translation3::from(Vector3::from(t)),
            rot.to_rotation_matrix(),
        )
    }

    fn geometry() -> impl Strategy<Value = Geometry> {
        prop_oneof![
            (0.01..0.1f64, 0.0..0.3f64)
                .prop_map(|(radius, length)| Geometry::Capsule { radius, length }),
            (0.01..0.1f64).prop_map(|radius| Geometry::Sphere { radius }),
            (0.01..0.4f64, 0.01..0.4f64, 0.001..0.3f64).prop_map(|(x, y, z)| Geometry::Box {
                size: Vector3::new(x, y, z)
            }),
        ]
    }

    /// Minimum over `t ∈ [0, 1]` of a convex function, by ternary search.
    fn ternary(f: impl Fn(f64) -> f64) -> f64 {
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..200 {
            let (m1, m2) = (lo + (hi - lo) / 3.0, hi - (hi - lo) / 3.0);
            if f(m1) <= f(m2) {
                hi = m2;
            } else {
                lo = m1;
            }
        }
        f(0.5 * (lo + hi)).min(f(0.0)).min(f(1.0))
    }

    /// An independent f64 reference for the core distance: nested ternary searches over the
    /// segment parameters (the distances are convex in them).
    fn reference_core(a: &Placed, b: &Placed) -> Option<f64> {
        let point_to = |x: Vector3<f64>, b: &Placed| -> Option<f64> {
            match b {
                Placed::Swept { p, q, .. } => Some(ternary(|t| (p + (q - p) * t - x).norm())),
                Placed::Box { inv, half, .. } => {
                    let l = inv.transform_point(&Point3::from(x)).coords;
                    Some((l - l.inf(half).sup(&-half)).norm())
                }
                Placed::Other => None,
            }
        };
        match a {
            Placed::Swept { p, q, .. } => {
                point_to(*p, b)?;
                Some(ternary(|s| {
                    point_to(p + (q - p) * s, b).unwrap_or(f64::NAN)
                }))
            }
            Placed::Box { .. } => reference_core(b, a),
            Placed::Other => None,
        }
    }

    /// parry's intersection test of the shapes themselves.
    fn parry_intersects(
        ga: &Geometry,
        xa: &IsometryMatrix3<f64>,
        gb: &Geometry,
        xb: &IsometryMatrix3<f64>,
    ) -> bool {
        use astra_robots::geometry::to_parry_pose;
        let (sa, sb) = (ga.to_parry().unwrap(), gb.to_parry().unwrap());
        parry3d::query::intersection_test(
            &to_parry_pose(xa),
            sa.as_ref(),
            &to_parry_pose(xb),
            sb.as_ref(),
        )
        .unwrap()
        .intersecting
    }

    proptest! {
        #![proptest_config(config(2000, 41))]

        /// Where parry reports a positive distance, the fast path agrees (to f32 accuracy);
        /// where parry reports contact, the fast path says "intersecting".
        #[test]
        fn fast_path_matches_parry(
            ga in geometry(), gb in geometry(),
            ta in prop::array::uniform3(-0.3..0.3f64), ra in prop::array::uniform3(-3.0..3.0f64),
            tb in prop::array::uniform3(-0.3..0.3f64), rb in prop::array::uniform3(-3.0..3.0f64),
        ) {
            let (xa, xb) = (pose(ta, ra), pose(tb, rb));
            let (pa, pb) = (Prim::of(&ga).place(&xa), Prim::of(&gb).place(&xb));
            match core(&pa, &pb) {
                None => {
                    let both_boxes = matches!((pa, pb), (Placed::Box { .. }, Placed::Box { .. }));
                    prop_assert!(both_boxes, "only box pairs go to parry");
                }
                Some(c) => {
                    let d = c.dist2.sqrt();
                    let exact = reference_core(&pa, &pb).unwrap();
                    prop_assert!((d - exact).abs() < 1e-9, "fast {} reference {}", d, exact);
                    // parry's GJK *distances* are not a usable reference: on segment/box and
                    // capsule/capsule pairs they come out millimetres long (0.25266 m where
                    // 2001 point queries along the segment, parry's own included, give
                    // 0.25160 m: `parry_gjk_report` in tests/collision.rs). Its intersection
                    // test agrees away from the boundary.
                    if (d - c.radius).abs() > 1e-4 {
                        prop_assert_eq!(c.intersecting(), parry_intersects(&ga, &xa, &gb, &xb));
                    }
                    // The witness points are as far apart as the cores.
                    prop_assert!(((c.pb - c.pa).norm() - d).abs() < 1e-12);
                    prop_assert_eq!(c.intersecting(), d <= c.radius);
                }
            }
        }
    }

    #[test]
    fn segment_box_cases() {
        let half = Vector3::new(0.5, 0.5, 0.5);
        // Parallel to a face, above it.
        let (t, b) = segment_box(
            &Vector3::new(-2.0, 0.0, 1.0),
            &Vector3::new(2.0, 0.0, 1.0),
            &half,
        );
        let on_seg = Vector3::new(-2.0 + 4.0 * t, 0.0, 1.0);
        assert!(((on_seg - b).norm() - 0.5).abs() < 1e-12);
        // Through the box: distance zero.
        let (t, b) = segment_box(
            &Vector3::new(-2.0, 0.1, 0.2),
            &Vector3::new(2.0, 0.1, 0.2),
            &half,
        );
        let on_seg = Vector3::new(-2.0 + 4.0 * t, 0.1, 0.2);
        assert!((on_seg - b).norm() < 1e-12);
        // Past a corner: the closest point is the corner.
        let (_, b) = segment_box(
            &Vector3::new(1.0, 2.0, 0.5),
            &Vector3::new(2.0, 1.0, 0.5),
            &half,
        );
        assert!((b - Vector3::new(0.5, 0.5, 0.5)).norm() < 1e-12);
        // Degenerate segment (a point).
        let p = Vector3::new(1.0, 1.0, 1.0);
        let (_, b) = segment_box(&p, &p, &half);
        assert!((b - half).norm() < 1e-12);
    }

    #[test]
    fn the_enclosing_capsule_of_a_capsule_is_that_capsule() {
        // Points on a capsule's surface (radius 0.05, core from -0.1 z to 0.2 z), rotated and
        // moved: the capsule found is that one, to within the centre's approximation.
        let x = pose([0.3, -0.2, 0.5], [0.4, -0.7, 0.2]);
        let mut points = Vec::new();
        for i in 0..24 {
            let phi = i as f64 * std::f64::consts::TAU / 24.0;
            for j in 0..=12 {
                let theta = j as f64 * std::f64::consts::PI / 12.0;
                let (s, c) = (theta.sin(), theta.cos());
                let z = if c >= 0.0 { 0.2 } else { -0.1 } + 0.05 * c;
                points.push(x * Point3::new(0.05 * s * phi.cos(), 0.05 * s * phi.sin(), z));
            }
            for k in 0..=10 {
                let z = -0.1 + 0.03 * k as f64;
                points.push(x * Point3::new(0.05 * phi.cos(), 0.05 * phi.sin(), z));
            }
        }
        let (a, b, r) = enclosing_capsule(&points).unwrap();
        assert!((r - 0.05).abs() < 1e-3, "radius {r}");
        assert!(
            ((b - a).norm() - 0.3).abs() < 3e-3,
            "length {}",
            (b - a).norm()
        );
        let ends = [
            x * Point3::new(0.0, 0.0, -0.1),
            x * Point3::new(0.0, 0.0, 0.2),
        ];
        let near = |p: &Vector3<f64>| {
            ends.iter()
                .map(|e| (e.coords - p).norm())
                .fold(1.0, f64::min)
        };
        assert!(near(&a) < 3e-3 && near(&b) < 3e-3, "{a} {b}");
    }

    proptest! {
        #![proptest_config(config(200, 0x5eed_ca95))]
        /// Every point is inside the capsule, which is no bigger than the ball about the
        /// points' mean (the bound it replaces).
        #[test]
        fn the_enclosing_capsule_holds_every_point(
            pts in prop::collection::vec((-0.3..0.3f64, -0.1..0.1f64, -0.05..0.05f64), 1..60),
            r in prop::array::uniform3(-3.0..3.0f64),
        ) {
            let x = pose([0.1, 0.2, 0.3], r);
            let points: Vec<Point3<f64>> = pts.iter().map(|&(a, b, c)| x * Point3::new(a, b, c)).collect();
            // As constructed, before the radius is measured and padded.
            let (fa, fb, fitted) = fitted_capsule(&points).unwrap();
            for p in &points {
                let (on, _) = segment_segment(&fa, &fb, &p.coords, &p.coords);
                prop_assert!((p.coords - on).norm() <= fitted + 1e-9, "{p} {}", (p.coords - on).norm() - fitted);
            }
            let (a, b, radius) = enclosing_capsule(&points).unwrap();
            prop_assert!(a == fa && b == fb && (radius - fitted - 1e-5).abs() < 1e-9);
            let n = points.len() as f64;
            let mean = points.iter().fold(Vector3::zeros(), |s, p| s + p.coords) / n;
            let ball = points.iter().map(|p| (p.coords - mean).norm()).fold(0.0, f64::max) + 1e-5;
            let capsule = std::f64::consts::PI * radius * radius * ((b - a).norm() + 4.0 * radius / 3.0);
            prop_assert!(capsule <= 4.0 / 3.0 * std::f64::consts::PI * ball.powi(3) * (1.0 + 1e-6));
        }
    }

    #[test]
    fn no_enclosing_capsule_of_nothing_or_nan() {
        assert!(enclosing_capsule(&[]).is_none());
        assert!(enclosing_capsule(&[Point3::new(0.0, f64::NAN, 0.0)]).is_none());
        let one = enclosing_capsule(&[Point3::new(1.0, 2.0, 3.0)]).unwrap();
        assert!((one.0 - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-9 && one.2 < 1e-4);
    }
}
