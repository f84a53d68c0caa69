//! Geometry for the simulator: a small `f32` vector type, rays, analytic primitives
//! (oriented boxes, vertical cylinders, ellipsoids) and the ground height field.

use std::ops::{Add, Mul, Neg, Sub};

/// A 3-vector of `f32` (the ray caster's hot loop stays in single precision).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct V3 {
    /// x, metres.
    pub x: f32,
    /// y, metres.
    pub y: f32,
    /// z, metres.
    pub z: f32,
}

impl V3 {
    /// Builds a vector.
    pub const fn new(x: f32, y: f32, z: f32) -> Self {
        V3 { x, y, z }
    }
    /// Dot product.
    #[inline]
    pub fn dot(self, o: V3) -> f32 {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    /// Cross product.
    #[inline]
    pub fn cross(self, o: V3) -> V3 {
        V3::new(
            self.y * o.z - self.z * o.y,
            self.z * o.x - self.x * o.z,
            self.x * o.y - self.y * o.x,
        )
    }
    /// Euclidean length.
    #[inline]
    pub fn norm(self) -> f32 {
        self.dot(self).sqrt()
    }
    /// Unit vector (the zero vector stays zero).
    #[inline]
    pub fn normalized(self) -> V3 {
        let n = self.norm();
        if n > 0.0 { self * (1.0 / n) } else { self }
    }
}

impl Add for V3 {
    type Output = V3;
    #[inline]
    fn add(self, o: V3) -> V3 {
        V3::new(self.x + o.x, self.y + o.y, self.z + o.z)
    }
}
impl Sub for V3 {
    type Output = V3;
    #[inline]
    fn sub(self, o: V3) -> V3 {
        V3::new(self.x - o.x, self.y - o.y, self.z - o.z)
    }
}
impl Mul<f32> for V3 {
    type Output = V3;
    #[inline]
    fn mul(self, s: f32) -> V3 {
        V3::new(self.x * s, self.y * s, self.z * s)
    }
}
impl Neg for V3 {
    type Output = V3;
    #[inline]
    fn neg(self) -> V3 {
        V3::new(-self.x, -self.y, -self.z)
    }
}

/// A ray `o + t d` with unit direction `d`.
#[derive(Debug, Clone, Copy)]
pub struct Ray {
    /// Origin.
    pub o: V3,
    /// Unit direction.
    pub d: V3,
}

/// An analytic primitive.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// A box rotated about the vertical axis: centre, half extents along its own axes,
    /// and the cosine and sine of its yaw.
    OBox {
        /// Centre.
        c: V3,
        /// Half extents (local x, y, z).
        h: V3,
        /// cos(yaw).
        cos: f32,
        /// sin(yaw).
        sin: f32,
    },
    /// A vertical cylinder with flat caps.
    Cylinder {
        /// Axis x.
        cx: f32,
        /// Axis y.
        cy: f32,
        /// Bottom.
        z0: f32,
        /// Top.
        z1: f32,
        /// Radius.
        r: f32,
    },
    /// An axis-aligned ellipsoid (a sphere when the radii are equal).
    Ellipsoid {
        /// Centre.
        c: V3,
        /// Radii.
        r: V3,
    },
}

/// Hits closer than this are ignored (self-intersection guard).
pub const T_EPS: f32 = 1e-3;

impl Shape {
    /// An oriented box from its centre, full size and yaw (radians).
    pub fn obox(c: V3, size: V3, yaw: f32) -> Shape {
        Shape::OBox {
            c,
            h: size * 0.5,
            cos: yaw.cos(),
            sin: yaw.sin(),
        }
    }

    /// The interval `[t_in, t_out]` over which the ray is inside the shape, clipped to
    /// `t > T_EPS`; `None` when the ray misses or the interval ends before `T_EPS` or
    /// starts after `t_max`.
    #[inline]
    pub fn intersect(&self, ray: &Ray, t_max: f32) -> Option<(f32, f32)> {
        let (t0, t1) = match *self {
            Shape::OBox { c, h, cos, sin } => {
                let p = ray.o - c;
                // Rotate into the box frame (by -yaw).
                let o = V3::new(cos * p.x + sin * p.y, -sin * p.x + cos * p.y, p.z);
                let d = V3::new(
                    cos * ray.d.x + sin * ray.d.y,
                    -sin * ray.d.x + cos * ray.d.y,
                    ray.d.z,
                );
                let mut t0 = f32::NEG_INFINITY;
                let mut t1 = f32::INFINITY;
                for (oi, di, hi) in [(o.x, d.x, h.x), (o.y, d.y, h.y), (o.z, d.z, h.z)] {
                    if di.abs() < 1e-12 {
                        if oi.abs() > hi {
                            return None;
                        }
                    } else {
                        let inv = 1.0 / di;
                        let a = (-hi - oi) * inv;
                        let b = (hi - oi) * inv;
                        let (a, b) = if a < b { (a, b) } else { (b, a) };
                        t0 = t0.max(a);
                        t1 = t1.min(b);
                        if t0 > t1 {
                            return None;
                        }
                    }
                }
                (t0, t1)
            }
            Shape::Cylinder { cx, cy, z0, z1, r } => {
                let ox = ray.o.x - cx;
                let oy = ray.o.y - cy;
                let a = ray.d.x * ray.d.x + ray.d.y * ray.d.y;
                let (mut t0, mut t1);
                if a < 1e-12 {
                    if ox * ox + oy * oy > r * r {
                        return None;
                    }
                    t0 = f32::NEG_INFINITY;
                    t1 = f32::INFINITY;
                } else {
                    let b = ox * ray.d.x + oy * ray.d.y;
                    let c = ox * ox + oy * oy - r * r;
                    let disc = b * b - a * c;
                    if disc < 0.0 {
                        return None;
                    }
                    let s = disc.sqrt();
                    t0 = (-b - s) / a;
                    t1 = (-b + s) / a;
                }
                if ray.d.z.abs() < 1e-12 {
                    if ray.o.z < z0 || ray.o.z > z1 {
                        return None;
                    }
                } else {
                    let inv = 1.0 / ray.d.z;
                    let a = (z0 - ray.o.z) * inv;
                    let b = (z1 - ray.o.z) * inv;
                    let (a, b) = if a < b { (a, b) } else { (b, a) };
                    t0 = t0.max(a);
                    t1 = t1.min(b);
                }
                if t0 > t1 {
                    return None;
                }
                (t0, t1)
            }
            Shape::Ellipsoid { c, r } => {
                let p = ray.o - c;
                let o = V3::new(p.x / r.x, p.y / r.y, p.z / r.z);
                let d = V3::new(ray.d.x / r.x, ray.d.y / r.y, ray.d.z / r.z);
                let a = d.dot(d);
                let b = o.dot(d);
                let cc = o.dot(o) - 1.0;
                let disc = b * b - a * cc;
                if disc < 0.0 {
                    return None;
                }
                let s = disc.sqrt();
                ((-b - s) / a, (-b + s) / a)
            }
        };
        if t1 < T_EPS || t0 > t_max {
            return None;
        }
        Some((t0.max(T_EPS), t1))
    }

    /// Outward unit normal at a surface point `p`.
    pub fn normal(&self, p: V3) -> V3 {
        match *self {
            Shape::OBox { c, h, cos, sin } => {
                let q = p - c;
                let l = V3::new(cos * q.x + sin * q.y, -sin * q.x + cos * q.y, q.z);
                let rx = (l.x / h.x).abs();
                let ry = (l.y / h.y).abs();
                let rz = (l.z / h.z).abs();
                let n = if rx >= ry && rx >= rz {
                    V3::new(l.x.signum(), 0.0, 0.0)
                } else if ry >= rz {
                    V3::new(0.0, l.y.signum(), 0.0)
                } else {
                    V3::new(0.0, 0.0, l.z.signum())
                };
                V3::new(cos * n.x - sin * n.y, sin * n.x + cos * n.y, n.z)
            }
            Shape::Cylinder { cx, cy, z0, z1, r } => {
                let dx = p.x - cx;
                let dy = p.y - cy;
                let radial = (dx * dx + dy * dy).sqrt();
                if (p.z - z1).abs() < 1e-3 && radial < r - 1e-3 {
                    V3::new(0.0, 0.0, 1.0)
                } else if (p.z - z0).abs() < 1e-3 && radial < r - 1e-3 {
                    V3::new(0.0, 0.0, -1.0)
                } else {
                    V3::new(dx, dy, 0.0).normalized()
                }
            }
            Shape::Ellipsoid { c, r } => {
                let q = p - c;
                V3::new(q.x / (r.x * r.x), q.y / (r.y * r.y), q.z / (r.z * r.z)).normalized()
            }
        }
    }

    /// Axis-aligned bounds `(min, max)`.
    pub fn bounds(&self) -> (V3, V3) {
        match *self {
            Shape::OBox { c, h, cos, sin } => {
                let ex = (cos * h.x).abs() + (sin * h.y).abs();
                let ey = (sin * h.x).abs() + (cos * h.y).abs();
                (
                    V3::new(c.x - ex, c.y - ey, c.z - h.z),
                    V3::new(c.x + ex, c.y + ey, c.z + h.z),
                )
            }
            Shape::Cylinder { cx, cy, z0, z1, r } => {
                (V3::new(cx - r, cy - r, z0), V3::new(cx + r, cy + r, z1))
            }
            Shape::Ellipsoid { c, r } => (c - r, c + r),
        }
    }
}

/// Smooth ground height field `z = h(x, y)`: a gentle plane plus a long-wavelength
/// undulation. Slopes stay below about 5 %.
#[derive(Debug, Clone, PartialEq)]
pub struct Ground {
    /// Height at the origin.
    pub z0: f32,
    /// Plane slope along x.
    pub slope_x: f32,
    /// Plane slope along y.
    pub slope_y: f32,
    /// Undulation amplitude, metres.
    pub amp_m: f32,
    /// Wave numbers (rad/m).
    pub kx: f32,
    /// Wave number along y.
    pub ky: f32,
    /// Phases.
    pub phase_x: f32,
    /// Phase along y.
    pub phase_y: f32,
}

impl Ground {
    /// A flat ground at z = 0.
    pub fn flat() -> Ground {
        Ground {
            z0: 0.0,
            slope_x: 0.0,
            slope_y: 0.0,
            amp_m: 0.0,
            kx: 0.0,
            ky: 0.0,
            phase_x: 0.0,
            phase_y: 0.0,
        }
    }

    /// Height at (x, y).
    #[inline]
    pub fn height(&self, x: f32, y: f32) -> f32 {
        self.z0
            + self.slope_x * x
            + self.slope_y * y
            + self.amp_m * (self.kx * x + self.phase_x).sin() * (self.ky * y + self.phase_y).cos()
    }

    /// Gradient (dh/dx, dh/dy).
    #[inline]
    pub fn gradient(&self, x: f32, y: f32) -> (f32, f32) {
        let sx = (self.kx * x + self.phase_x).sin();
        let cx = (self.kx * x + self.phase_x).cos();
        let sy = (self.ky * y + self.phase_y).sin();
        let cy = (self.ky * y + self.phase_y).cos();
        (
            self.slope_x + self.amp_m * self.kx * cx * cy,
            self.slope_y - self.amp_m * self.ky * sx * sy,
        )
    }

    /// Upward unit normal at (x, y).
    pub fn normal(&self, x: f32, y: f32) -> V3 {
        let (gx, gy) = self.gradient(x, y);
        V3::new(-gx, -gy, 1.0).normalized()
    }

    /// Distance along the ray to the ground, if it is reached before `t_max`
    /// (Newton iterations from the tangent-plane estimate).
    #[inline]
    pub fn intersect(&self, ray: &Ray, t_max: f32) -> Option<f32> {
        // Slopes are below ~6 %: a ray rising faster never meets the ground.
        if ray.d.z > 0.06 {
            return None;
        }
        let (gx, gy) = self.gradient(ray.o.x, ray.o.y);
        let g0 = ray.o.z - self.height(ray.o.x, ray.o.y);
        let dg0 = ray.d.z - (gx * ray.d.x + gy * ray.d.y);
        if dg0 >= -1e-4 {
            return None;
        }
        let mut t = -g0 / dg0;
        if t.is_nan() || t <= 0.0 || t > 2.0 * t_max + 10.0 {
            return None;
        }
        for _ in 0..5 {
            let p = ray.o + ray.d * t;
            let g = p.z - self.height(p.x, p.y);
            let (gx, gy) = self.gradient(p.x, p.y);
            let dg = ray.d.z - (gx * ray.d.x + gy * ray.d.y);
            if dg.abs() < 1e-6 {
                return None;
            }
            let step = g / dg;
            t -= step;
            if step.abs() < 1e-4 {
                break;
            }
        }
        let p = ray.o + ray.d * t;
        let g = p.z - self.height(p.x, p.y);
        if t > T_EPS && t <= t_max && g.abs() < 5e-3 {
            Some(t)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ray(o: [f32; 3], d: [f32; 3]) -> Ray {
        Ray {
            o: V3::new(o[0], o[1], o[2]),
            d: V3::new(d[0], d[1], d[2]).normalized(),
        }
    }

    #[test]
    fn box_hits_at_known_distances() {
        // Unit cube of size 2 centred at (10, 0, 0), not rotated: entry at 9, exit at 11.
        let b = Shape::obox(V3::new(10.0, 0.0, 0.0), V3::new(2.0, 2.0, 2.0), 0.0);
        let (t0, t1) = b
            .intersect(&ray([0.0; 3], [1.0, 0.0, 0.0]), 100.0)
            .expect("hit");
        assert!((t0 - 9.0).abs() < 1e-4 && (t1 - 11.0).abs() < 1e-4);
        let n = b.normal(V3::new(9.0, 0.0, 0.0));
        assert!((n.x + 1.0).abs() < 1e-6);
        // Rotated by 45 degrees: the nearest corner is at 10 - sqrt(2).
        let r = Shape::obox(
            V3::new(10.0, 0.0, 0.0),
            V3::new(2.0, 2.0, 2.0),
            std::f32::consts::FRAC_PI_4,
        );
        let (t0, _) = r
            .intersect(&ray([0.0; 3], [1.0, 0.0, 0.0]), 100.0)
            .expect("hit");
        assert!((t0 - (10.0 - 2f32.sqrt())).abs() < 1e-4, "{t0}");
        // Misses above, and beyond t_max.
        assert!(
            b.intersect(&ray([0.0, 0.0, 1.5], [1.0, 0.0, 0.0]), 100.0)
                .is_none()
        );
        assert!(b.intersect(&ray([0.0; 3], [1.0, 0.0, 0.0]), 8.0).is_none());
        // Behind the ray.
        assert!(
            b.intersect(&ray([0.0; 3], [-1.0, 0.0, 0.0]), 100.0)
                .is_none()
        );
    }

    #[test]
    fn cylinder_hits_side_and_cap() {
        let c = Shape::Cylinder {
            cx: 5.0,
            cy: 0.0,
            z0: 0.0,
            z1: 3.0,
            r: 0.5,
        };
        let (t0, t1) = c
            .intersect(&ray([0.0, 0.0, 1.0], [1.0, 0.0, 0.0]), 100.0)
            .expect("side");
        assert!((t0 - 4.5).abs() < 1e-4 && (t1 - 5.5).abs() < 1e-4);
        // From straight above: the top cap at distance 10 - 3 = 7.
        let (t0, _) = c
            .intersect(&ray([5.0, 0.0, 10.0], [0.0, 0.0, -1.0]), 100.0)
            .expect("cap");
        assert!((t0 - 7.0).abs() < 1e-4);
        assert!((c.normal(V3::new(5.0, 0.0, 3.0)).z - 1.0).abs() < 1e-6);
        // Above the top: miss.
        assert!(
            c.intersect(&ray([0.0, 0.0, 3.5], [1.0, 0.0, 0.0]), 100.0)
                .is_none()
        );
        // 45 degrees down from (0,0,6): meets the side x = 4.5 at z = 1.5, t = 4.5 sqrt 2.
        let (t0, _) = c
            .intersect(&ray([0.0, 0.0, 6.0], [1.0, 0.0, -1.0]), 100.0)
            .expect("slanted");
        assert!((t0 - 4.5 * 2f32.sqrt()).abs() < 1e-3);
        // From (0,0,4) the ray passes below the bottom at x = 4.5 (z = -0.5): miss.
        assert!(
            c.intersect(&ray([0.0, 0.0, 4.0], [1.0, 0.0, -1.0]), 100.0)
                .is_none()
        );
    }

    #[test]
    fn ellipsoid_and_sphere_hits() {
        let s = Shape::Ellipsoid {
            c: V3::new(0.0, 10.0, 0.0),
            r: V3::new(2.0, 2.0, 2.0),
        };
        let (t0, t1) = s
            .intersect(&ray([0.0; 3], [0.0, 1.0, 0.0]), 100.0)
            .expect("sphere");
        assert!((t0 - 8.0).abs() < 1e-4 && (t1 - 12.0).abs() < 1e-4);
        let e = Shape::Ellipsoid {
            c: V3::new(0.0, 10.0, 0.0),
            r: V3::new(1.0, 3.0, 1.0),
        };
        let (t0, _) = e
            .intersect(&ray([0.0; 3], [0.0, 1.0, 0.0]), 100.0)
            .expect("ellipsoid");
        assert!((t0 - 7.0).abs() < 1e-4);
        // Passes beside at x = 1.5 > radius 1.
        assert!(
            e.intersect(&ray([1.5, 0.0, 0.0], [0.0, 1.0, 0.0]), 100.0)
                .is_none()
        );
        let n = e.normal(V3::new(0.0, 7.0, 0.0));
        assert!((n.y + 1.0).abs() < 1e-6);
    }

    #[test]
    fn ground_plane_and_slope() {
        let g = Ground::flat();
        // From 1.73 m height, 45 degrees down: distance 1.73 * sqrt 2.
        let t = g
            .intersect(&ray([0.0, 0.0, 1.73], [1.0, 0.0, -1.0]), 100.0)
            .expect("ground");
        assert!((t - 1.73 * 2f32.sqrt()).abs() < 1e-3, "{t}");
        assert!(
            g.intersect(&ray([0.0, 0.0, 1.73], [1.0, 0.0, 0.1]), 100.0)
                .is_none()
        );
        // A 2 % slope rising along x: a ray 10 % down from height 2 meets z = 0.02 x at
        // x = 2 / 0.12.
        let mut s = Ground::flat();
        s.slope_x = 0.02;
        s.amp_m = 0.5;
        s.kx = 0.01;
        s.ky = 0.0;
        let r = ray([0.0, 0.0, 2.0], [1.0, 0.0, -0.1]);
        let t = s.intersect(&r, 100.0).expect("sloped");
        let p = r.o + r.d * t;
        assert!((p.z - s.height(p.x, p.y)).abs() < 1e-3);
        assert!(p.x > 10.0 && p.x < 20.0, "{p:?}");
    }
}
