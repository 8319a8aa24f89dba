//! A planar LiDAR: beams ray-cast against wall segments and circular obstacles.
//!
//! Geometry only, no noise and no clamping: [`Scene::cast`] gives the exact distance to the
//! first surface along a ray, or `None` when nothing is hit. The TurtleBot3 world adds the
//! sensor's range limits and noise on top.

use glam::DVec2;

/// A wall: the segment from `a` to `b`, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// One end.
    pub a: DVec2,
    /// The other end.
    pub b: DVec2,
}

impl Segment {
    /// The segment from `(ax, ay)` to `(bx, by)`.
    pub const fn new(ax: f64, ay: f64, bx: f64, by: f64) -> Self {
        Self {
            a: DVec2::new(ax, ay),
            b: DVec2::new(bx, by),
        }
    }

    /// Distance from `p` to the nearest point of the segment.
    pub fn distance_to(&self, p: DVec2) -> f64 {
        let ab = self.b - self.a;
        let len2 = ab.length_squared();
        let t = if len2 > 0.0 {
            ((p - self.a).dot(ab) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (self.a + ab * t).distance(p)
    }
}

/// A circular obstacle (a cylinder seen from above), m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    /// Centre.
    pub centre: DVec2,
    /// Radius.
    pub radius: f64,
}

/// Everything a beam can hit.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scene {
    /// Walls.
    pub walls: Vec<Segment>,
    /// Cylinders, where they are now.
    pub circles: Vec<Circle>,
}

/// Distance along the ray `origin + t·dir` (`dir` a unit vector) to `seg`, if it is hit at
/// `t ≥ 0`.
pub fn ray_segment(origin: DVec2, dir: DVec2, seg: &Segment) -> Option<f64> {
    let e = seg.b - seg.a;
    let denom = dir.perp_dot(e);
    if denom.abs() < 1e-12 {
        // Parallel: a grazing ray along a wall does not count as a return.
        return None;
    }
    let w = seg.a - origin;
    let t = w.perp_dot(e) / denom;
    let u = w.perp_dot(dir) / denom;
    (t >= 0.0 && (0.0..=1.0).contains(&u)).then_some(t)
}

/// Distance along the ray `origin + t·dir` (`dir` a unit vector) to the circle's boundary,
/// if it is hit at `t ≥ 0`. From inside the circle the exit point counts.
pub fn ray_circle(origin: DVec2, dir: DVec2, c: &Circle) -> Option<f64> {
    let oc = c.centre - origin;
    let along = oc.dot(dir);
    let miss2 = oc.length_squared() - along * along;
    let r2 = c.radius * c.radius;
    if miss2 > r2 {
        return None;
    }
    let half = (r2 - miss2).sqrt();
    let near = along - half;
    let far = along + half;
    if near >= 0.0 {
        Some(near)
    } else if far >= 0.0 {
        Some(far)
    } else {
        None
    }
}

impl Scene {
    /// Distance to the first surface along the ray from `origin` at `angle` (rad,
    /// counter-clockwise from +x), or `None` if nothing is hit.
    pub fn cast(&self, origin: DVec2, angle: f64) -> Option<f64> {
        let dir = DVec2::from_angle(angle);
        let walls = self
            .walls
            .iter()
            .filter_map(|s| ray_segment(origin, dir, s));
        let circles = self
            .circles
            .iter()
            .filter_map(|c| ray_circle(origin, dir, c));
        walls.chain(circles).min_by(f64::total_cmp)
    }

    /// Distance from `p` to the nearest surface (wall or cylinder boundary).
    pub fn clearance(&self, p: DVec2) -> f64 {
        let walls = self.walls.iter().map(|s| s.distance_to(p));
        let circles = self
            .circles
            .iter()
            .map(|c| (c.centre.distance(p) - c.radius).max(0.0));
        walls.chain(circles).fold(f64::INFINITY, f64::min)
    }
}

/// The four walls of a square of half-side `h`, m, centred on the origin.
pub fn square(h: f64) -> Vec<Segment> {
    vec![
        Segment::new(-h, -h, h, -h),
        Segment::new(h, -h, h, h),
        Segment::new(h, h, -h, h),
        Segment::new(-h, h, -h, -h),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    const EPS: f64 = 1e-12;

    #[test]
    fn beams_from_the_centre_of_a_square_hit_the_walls_where_trigonometry_says() {
        let scene = Scene {
            walls: square(1.925),
            circles: vec![],
        };
        let o = DVec2::ZERO;
        // Straight at a wall: the half-width; on the diagonal: √2 of it.
        for a in [0.0, FRAC_PI_2, PI, -FRAC_PI_2] {
            assert!((scene.cast(o, a).unwrap() - 1.925).abs() < EPS);
        }
        assert!((scene.cast(o, FRAC_PI_4).unwrap() - 1.925 * 2f64.sqrt()).abs() < 1e-9);
        // 30° off the +x wall: 1.925 / cos 30°.
        let a = 30f64.to_radians();
        assert!((scene.cast(o, a).unwrap() - 1.925 / a.cos()).abs() < 1e-9);
        // From an off-centre point, looking left at the y = 1.925 wall: 1.925 − 0.5.
        let p = DVec2::new(0.3, 0.5);
        assert!((scene.cast(p, FRAC_PI_2).unwrap() - 1.425).abs() < 1e-9);
        assert!((scene.clearance(p) - (1.925 - 0.5)).abs() < 1e-9);
    }

    #[test]
    fn beams_hit_a_cylinder_at_its_near_side_and_miss_past_its_edge() {
        let c = Circle {
            centre: DVec2::new(0.6, 0.6),
            radius: 0.15,
        };
        let scene = Scene {
            walls: vec![],
            circles: vec![c],
        };
        let o = DVec2::ZERO;
        // Straight at the centre: centre distance minus the radius.
        let d = 0.6 * 2f64.sqrt();
        assert!((scene.cast(o, FRAC_PI_4).unwrap() - (d - 0.15)).abs() < 1e-9);
        // Tangent: the ray passes the centre at distance r when sin(δ) = r / d.
        let delta = (0.15 / d).asin();
        assert!(scene.cast(o, FRAC_PI_4 + delta * 0.999).is_some());
        assert!(scene.cast(o, FRAC_PI_4 + delta * 1.001).is_none());
        // Off-centre hit: chord geometry, t = d·cos δ − √(r² − d² sin² δ).
        let delta = 0.1f64;
        let want = d * delta.cos() - (0.15f64.powi(2) - (d * delta.sin()).powi(2)).sqrt();
        assert!((scene.cast(o, FRAC_PI_4 + delta).unwrap() - want).abs() < 1e-9);
        // Behind the robot: nothing.
        assert!(scene.cast(o, FRAC_PI_4 + PI).is_none());
        assert!((scene.clearance(o) - (d - 0.15)).abs() < 1e-9);
    }

    #[test]
    fn the_nearest_surface_wins_and_segment_ends_are_respected() {
        let scene = Scene {
            walls: vec![Segment::new(1.0, -0.2, 1.0, 0.2)],
            circles: vec![Circle {
                centre: DVec2::new(2.0, 0.0),
                radius: 0.3,
            }],
        };
        assert!((scene.cast(DVec2::ZERO, 0.0).unwrap() - 1.0).abs() < EPS);
        // Above the segment's end the cylinder is the first return: its boundary at
        // y = 0.25, x = 2 − √(0.3² − 0.25²), along a horizontal ray.
        let p = DVec2::new(0.0, 0.25);
        let want = 2.0 - (0.09f64 - 0.0625).sqrt();
        assert!((scene.cast(p, 0.0).unwrap() - want).abs() < 1e-9);
        // Parallel to the wall: no return from it.
        assert!(ray_segment(DVec2::new(1.0, -1.0), DVec2::Y, &scene.walls[0]).is_none());
    }
}
