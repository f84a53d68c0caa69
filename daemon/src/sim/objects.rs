//! World generation: objects placed beside the roads (buildings with facades, street
//! furniture, vegetation, parked cars) and the dynamic actors of each drive.

use super::SimError;
use super::geometry::{Ground, Shape, V3};
use super::presets::{Preset, Style};
use super::world::{DynObject, Prim, Road, World, class};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Instance ids are stored in 16 bits of a SemanticKITTI label.
pub const MAX_INSTANCE: u32 = 0xFFFF;

/// Occupancy value of a drive corridor.
const CORRIDOR: u8 = 4;

/// Occupancy raster (1 m cells): 0 free, 1 carriageway/parking, 2 sidewalk, 3 taken,
/// 4 drive corridor.
struct Occupancy {
    x0: f32,
    y0: f32,
    nx: usize,
    ny: usize,
    cells: Vec<u8>,
}

impl Occupancy {
    fn idx(&self, x: f32, y: f32) -> Option<usize> {
        let fx = x - self.x0;
        let fy = y - self.y0;
        if fx < 0.0 || fy < 0.0 {
            return None;
        }
        let (ix, iy) = (fx as usize, fy as usize);
        (ix < self.nx && iy < self.ny).then_some(iy * self.nx + ix)
    }
    fn get(&self, x: f32, y: f32) -> u8 {
        self.idx(x, y).map_or(3, |i| self.cells[i])
    }
    fn set(&mut self, x: f32, y: f32, v: u8) {
        if let Some(i) = self.idx(x, y) {
            self.cells[i] = v;
        }
    }
}

/// Frame of a road side: origin on the centreline, `dir` along the road, `out` away
/// from the centre towards this side.
#[derive(Clone, Copy)]
struct Side {
    a: [f32; 2],
    dir: [f32; 2],
    out: [f32; 2],
    yaw: f32,
}

impl Side {
    fn at(&self, s: f32, o: f32) -> [f32; 2] {
        [
            self.a[0] + self.dir[0] * s + self.out[0] * o,
            self.a[1] + self.dir[1] * s + self.out[1] * o,
        ]
    }
}

/// Car body shapes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CarShape {
    /// Saloon.
    Sedan,
    /// Short hatchback.
    Hatchback,
    /// Tall SUV.
    Suv,
    /// Box van.
    Van,
}

/// Primitives of a car standing at `p` (ground height `z`) with heading `yaw`.
pub fn car_prims(
    p: [f32; 2],
    z: f32,
    yaw: f32,
    shape: CarShape,
    instance: u32,
    reflectance: f32,
    colour: [u8; 3],
) -> Vec<Prim> {
    let (c, s) = (yaw.cos(), yaw.sin());
    let at = |along: f32, up: f32| V3::new(p[0] + c * along, p[1] + s * along, z + up);
    // (length, width, body bottom, body top, cabin length, cabin height, cabin shift)
    let (l, w, b0, b1, cl, ch, cs) = match shape {
        CarShape::Sedan => (4.6, 1.8, 0.3, 0.95, 2.5, 0.5, -0.2),
        CarShape::Hatchback => (3.9, 1.75, 0.3, 0.95, 2.3, 0.55, -0.45),
        CarShape::Suv => (4.7, 1.9, 0.4, 1.15, 2.9, 0.65, -0.35),
        CarShape::Van => (5.0, 2.0, 0.35, 2.1, 0.0, 0.0, 0.0),
    };
    let mut v = vec![Prim::solid(
        Shape::obox(at(0.0, (b0 + b1) * 0.5), V3::new(l, w, b1 - b0), yaw),
        class::CAR,
        instance,
        reflectance,
        colour,
    )];
    if cl > 0.0 {
        v.push(Prim::solid(
            Shape::obox(at(cs, b1 + ch * 0.5), V3::new(cl, w * 0.92, ch), yaw),
            class::CAR,
            instance,
            (reflectance * 0.5).max(0.05),
            [colour[0] / 2, colour[1] / 2, colour[2] / 2 + 40],
        ));
    } else {
        // Van: a short bonnet in front of the box.
        v.push(Prim::solid(
            Shape::obox(
                at(l * 0.5 + 0.4, b0 + 0.45),
                V3::new(0.8, w * 0.95, 0.9),
                yaw,
            ),
            class::CAR,
            instance,
            reflectance,
            colour,
        ));
    }
    // Wheels: four short vertical cylinders under the body corners.
    for (fa, fw) in [(0.33, 0.42), (0.33, -0.42), (-0.33, 0.42), (-0.33, -0.42)] {
        let q = V3::new(
            p[0] + c * l * fa - s * w * fw,
            p[1] + s * l * fa + c * w * fw,
            z,
        );
        v.push(Prim::solid(
            Shape::Cylinder {
                cx: q.x,
                cy: q.y,
                z0: z,
                z1: z + b0 + 0.05,
                r: 0.3,
            },
            class::CAR,
            instance,
            0.05,
            [20, 20, 20],
        ));
    }
    v
}

/// Primitives of a pedestrian at `p`.
pub fn person_prims(p: [f32; 2], z: f32, instance: u32, colour: [u8; 3]) -> Vec<Prim> {
    vec![
        Prim::solid(
            Shape::Cylinder {
                cx: p[0],
                cy: p[1],
                z0: z,
                z1: z + 1.45,
                r: 0.22,
            },
            class::PERSON,
            instance,
            0.35,
            colour,
        ),
        Prim::solid(
            Shape::Ellipsoid {
                c: V3::new(p[0], p[1], z + 1.6),
                r: V3::new(0.12, 0.12, 0.14),
            },
            class::PERSON,
            instance,
            0.4,
            [220, 180, 150],
        ),
    ]
}

struct Gen<'a> {
    rng: ChaCha8Rng,
    preset: &'a Preset,
    lookup: World,
    occ: Occupancy,
    prims: Vec<Prim>,
    next_id: u32,
}

fn colour(rng: &mut ChaCha8Rng, lo: u8, hi: u8) -> [u8; 3] {
    [
        rng.random_range(lo..=hi),
        rng.random_range(lo..=hi),
        rng.random_range(lo..=hi),
    ]
}

impl Gen<'_> {
    fn id(&mut self) -> u32 {
        self.next_id += 1;
        self.next_id
    }
    fn z(&self, p: [f32; 2]) -> f32 {
        self.lookup.ground.height(p[0], p[1])
    }
    /// True when `p` is not on any carriageway or parking strip.
    fn off_road(&self, p: [f32; 2]) -> bool {
        match self.lookup.nearest_road(p[0], p[1]) {
            Some((i, d, _)) => d >= self.lookup.roads[i].paved_half_m() + 0.2,
            None => true,
        }
    }
    /// Checks that a rectangle (along `side`, from `s0..s1` and offsets `o0..o1`) only
    /// covers cells whose value is allowed, then marks it taken.
    fn claim(&mut self, side: &Side, s0: f32, s1: f32, o0: f32, o1: f32, allow: &[u8]) -> bool {
        let step = 0.5;
        let ns = ((s1 - s0) / step).ceil().max(1.0) as usize;
        let no = ((o1 - o0) / step).ceil().max(1.0) as usize;
        let mut cells = Vec::with_capacity((ns + 1) * (no + 1));
        for i in 0..=ns {
            for j in 0..=no {
                let p = side.at(
                    s0 + (s1 - s0) * i as f32 / ns as f32,
                    o0 + (o1 - o0) * j as f32 / no as f32,
                );
                if !allow.contains(&self.occ.get(p[0], p[1])) {
                    return false;
                }
                cells.push(p);
            }
        }
        for p in cells {
            self.occ.set(p[0], p[1], 3);
        }
        true
    }
    fn claim_point(&mut self, p: [f32; 2], allow: &[u8]) -> bool {
        if !allow.contains(&self.occ.get(p[0], p[1])) || !self.off_road(p) {
            return false;
        }
        self.occ.set(p[0], p[1], 3);
        true
    }

    fn push(&mut self, shape: Shape, class: u16, id: u32, refl: f32, colour: [u8; 3]) {
        self.prims.push(Prim::solid(shape, class, id, refl, colour));
    }

    fn tree(&mut self, p: [f32; 2]) {
        let id = self.id();
        let z = self.z(p);
        let r = &mut self.rng;
        let trunk_r = r.random_range(0.12..0.3f32);
        // Crowns start above 2 m (street trees are pruned for clearance over the road).
        let trunk_h = r.random_range(2.5..3.8f32);
        let rxy = r.random_range(1.5..3.5f32);
        let rz = r.random_range(1.5..3.5f32);
        let jitter = r.random_range(-0.1..0.1f32);
        let bark = [r.random_range(70..100), 60, 40];
        let leaf = [40, r.random_range(90..150), 40];
        let refl = r.random_range(0.3..0.45f32);
        self.push(
            Shape::Cylinder {
                cx: p[0],
                cy: p[1],
                z0: z - 0.3,
                z1: z + trunk_h + rz * 0.5,
                r: trunk_r,
            },
            class::TRUNK,
            id,
            0.2,
            bark,
        );
        let mut crown = Prim::solid(
            Shape::Ellipsoid {
                c: V3::new(p[0], p[1], z + trunk_h + rz * 0.9),
                r: V3::new(rxy, rxy, rz),
            },
            class::VEGETATION,
            id,
            refl,
            leaf,
        );
        let f = self.preset.foliage;
        crown.hit_prob = [
            (f[0] + jitter).clamp(0.05, 0.99),
            (f[1] + jitter).clamp(0.05, 0.99),
        ];
        crown.foliage = true;
        self.prims.push(crown);
    }

    fn bush(&mut self, p: [f32; 2]) {
        let id = self.id();
        let z = self.z(p);
        let rxy = self.rng.random_range(0.5..1.3f32);
        let rz = self.rng.random_range(0.4..1.0f32);
        let mut b = Prim::solid(
            Shape::Ellipsoid {
                c: V3::new(p[0], p[1], z + rz * 0.6),
                r: V3::new(rxy, rxy * 0.8, rz),
            },
            class::VEGETATION,
            id,
            0.35,
            [50, 120, 50],
        );
        let f = self.preset.foliage;
        b.hit_prob = [(f[0] + 0.15).min(0.95), (f[1] + 0.15).min(0.95)];
        b.foliage = true;
        self.prims.push(b);
    }

    fn lamp(&mut self, p: [f32; 2], side: &Side) {
        let id = self.id();
        let z = self.z(p);
        let h = self.rng.random_range(6.0..8.0f32);
        self.push(
            Shape::Cylinder {
                cx: p[0],
                cy: p[1],
                z0: z - 0.2,
                z1: z + h,
                r: 0.1,
            },
            class::POLE,
            id,
            0.35,
            [90, 90, 95],
        );
        // Arm reaching over the road, and the lamp head.
        let arm = 1.6;
        let c = [
            p[0] - side.out[0] * arm * 0.5,
            p[1] - side.out[1] * arm * 0.5,
        ];
        self.push(
            Shape::obox(
                V3::new(c[0], c[1], z + h - 0.1),
                V3::new(0.08, arm, 0.08),
                side.yaw,
            ),
            class::POLE,
            id,
            0.35,
            [90, 90, 95],
        );
        let hd = [p[0] - side.out[0] * arm, p[1] - side.out[1] * arm];
        self.push(
            Shape::obox(
                V3::new(hd[0], hd[1], z + h - 0.25),
                V3::new(0.3, 0.6, 0.2),
                side.yaw,
            ),
            class::POLE,
            id,
            0.5,
            [200, 200, 180],
        );
    }

    fn sign(&mut self, p: [f32; 2], side: &Side) {
        let id = self.id();
        let z = self.z(p);
        let h = self.rng.random_range(2.2..2.8f32);
        self.push(
            Shape::Cylinder {
                cx: p[0],
                cy: p[1],
                z0: z - 0.2,
                z1: z + h,
                r: 0.04,
            },
            class::POLE,
            id,
            0.35,
            [120, 120, 120],
        );
        let size = self.rng.random_range(0.5..0.9f32);
        // Plate facing traffic (its face normal along the road).
        self.push(
            Shape::obox(
                V3::new(p[0], p[1], z + h + size * 0.5),
                V3::new(0.05, size, size),
                side.yaw,
            ),
            class::TRAFFIC_SIGN,
            id,
            0.9,
            [200, 30, 30],
        );
    }

    fn utility_pole(&mut self, p: [f32; 2]) {
        let id = self.id();
        let z = self.z(p);
        let h = self.rng.random_range(7.0..10.0f32);
        self.push(
            Shape::Cylinder {
                cx: p[0],
                cy: p[1],
                z0: z - 0.2,
                z1: z + h,
                r: 0.15,
            },
            class::POLE,
            id,
            0.3,
            [110, 100, 90],
        );
    }

    fn shelter(&mut self, side: &Side, s: f32, o: f32) {
        let id = self.id();
        let p = side.at(s, o);
        let z = self.z(p);
        let (len, depth, h) = (4.0f32, 1.6f32, 2.5f32);
        let y = side.yaw;
        let col = [120, 130, 140];
        self.push(
            Shape::obox(V3::new(p[0], p[1], z + h), V3::new(len, depth, 0.1), y),
            class::OTHER_STRUCTURE,
            id,
            0.4,
            col,
        );
        let back = side.at(s, o + depth * 0.5);
        let mut glass = Prim::solid(
            Shape::obox(
                V3::new(back[0], back[1], z + 1.2),
                V3::new(len, 0.05, 2.2),
                y,
            ),
            class::OTHER_STRUCTURE,
            id,
            0.15,
            [160, 190, 200],
        );
        glass.hit_prob = [0.6, 0.6];
        self.prims.push(glass);
        for ds in [-len * 0.5, len * 0.5] {
            let q = side.at(s + ds, o);
            self.push(
                Shape::obox(V3::new(q[0], q[1], z + 1.2), V3::new(0.05, depth, 2.4), y),
                class::OTHER_STRUCTURE,
                id,
                0.4,
                col,
            );
        }
    }

    /// A straight barrier along the road: fence (porous mesh with posts), wall or hedge.
    fn barrier(&mut self, side: &Side, s0: f32, s1: f32, o: f32, kind: u8) {
        if s1 - s0 < 1.0 || !self.claim(side, s0, s1, o - 0.4, o + 0.4, &[0]) {
            return;
        }
        let id = self.id();
        let mid = side.at((s0 + s1) * 0.5, o);
        let z = self.z(mid);
        let len = s1 - s0;
        match kind {
            0 => {
                let h = self.rng.random_range(1.2..2.0f32);
                let mut mesh = Prim::solid(
                    Shape::obox(
                        V3::new(mid[0], mid[1], z + h * 0.5 - 0.1),
                        V3::new(len, 0.05, h + 0.2),
                        side.yaw,
                    ),
                    class::FENCE,
                    id,
                    0.3,
                    [130, 130, 120],
                );
                mesh.hit_prob = [0.45, 0.45];
                self.prims.push(mesh);
                let n = (len / 2.5).ceil() as usize;
                for k in 0..=n {
                    let q = side.at(s0 + len * k as f32 / n as f32, o);
                    self.push(
                        Shape::Cylinder {
                            cx: q[0],
                            cy: q[1],
                            z0: z - 0.3,
                            z1: z + h,
                            r: 0.04,
                        },
                        class::FENCE,
                        id,
                        0.35,
                        [100, 100, 100],
                    );
                }
            }
            1 => {
                let h = self.rng.random_range(1.0..2.5f32);
                let c = colour(&mut self.rng, 120, 200);
                self.push(
                    Shape::obox(
                        V3::new(mid[0], mid[1], z + h * 0.5 - 0.2),
                        V3::new(len, 0.3, h + 0.4),
                        side.yaw,
                    ),
                    class::OTHER_STRUCTURE,
                    id,
                    0.35,
                    c,
                );
            }
            _ => {
                let h = self.rng.random_range(1.0..1.8f32);
                let f = self.preset.foliage;
                let mut hedge = Prim::solid(
                    Shape::obox(
                        V3::new(mid[0], mid[1], z + h * 0.5 - 0.2),
                        V3::new(len, 0.8, h + 0.4),
                        side.yaw,
                    ),
                    class::VEGETATION,
                    id,
                    0.4,
                    [40, 110, 40],
                );
                hedge.hit_prob = [(f[0] + 0.2).min(0.95), (f[1] + 0.3).min(0.95)];
                hedge.foliage = true;
                self.prims.push(hedge);
            }
        }
    }

    /// A building whose street facade starts `o` out from the centreline, spanning
    /// `s0..s0+w` along the road.
    fn building(&mut self, side: &Side, s0: f32, o: f32, w: f32, d: f32, h: f32) -> bool {
        if !self.claim(side, s0, s0 + w, o + 1.0, o + d + 0.4, &[0]) {
            return false;
        }
        let id = self.id();
        let front = side.at(s0 + w * 0.5, o);
        let z = self.z(front) - 0.5;
        let h = h + 0.5;
        let y = side.yaw;
        let c = colour(&mut self.rng, 110, 230);
        let refl = self.rng.random_range(0.15..0.5f32);
        let piers = self.rng.random_bool(0.6);
        let core_o = if piers { 0.4 } else { 0.0 };
        let cc = side.at(s0 + w * 0.5, o + core_o + d * 0.5);
        self.push(
            Shape::obox(V3::new(cc[0], cc[1], z + h * 0.5), V3::new(w, d, h), y),
            class::BUILDING,
            id,
            refl,
            c,
        );
        let bay = self.rng.random_range(3.0..4.5f32);
        let bays = ((w / bay).floor() as usize).max(1);
        let bay = w / bays as f32;
        if piers {
            for k in 0..=bays {
                let p = side.at(s0 + k as f32 * bay, o + 0.2);
                self.push(
                    Shape::obox(V3::new(p[0], p[1], z + h * 0.5), V3::new(0.5, 0.4, h), y),
                    class::BUILDING,
                    id,
                    refl,
                    [c[0] / 4 * 3, c[1] / 4 * 3, c[2] / 4 * 3],
                );
            }
        }
        // Doors.
        let doors = if w > 18.0 { 2 } else { 1 };
        for _ in 0..doors {
            let k = self.rng.random_range(0..bays);
            let p = side.at(s0 + (k as f32 + 0.5) * bay, o + core_o - 0.04);
            self.push(
                Shape::obox(
                    V3::new(p[0], p[1], z + 0.5 + 1.15),
                    V3::new(1.2, 0.1, 2.3),
                    y,
                ),
                class::BUILDING,
                id,
                0.25,
                [90, 60, 40],
            );
        }
        // Balconies on residential facades.
        if h > 7.0 && self.rng.random_bool(0.45) {
            let mut floor = 1;
            while (floor as f32) * 3.0 + 1.5 < h - 1.0 {
                for k in (0..bays).step_by(2) {
                    let sc = s0 + (k as f32 + 0.5) * bay;
                    let fz = z + 0.5 + floor as f32 * 3.0;
                    let slab = side.at(sc, o - 0.6);
                    self.push(
                        Shape::obox(
                            V3::new(slab[0], slab[1], fz),
                            V3::new(bay * 0.7, 1.2, 0.15),
                            y,
                        ),
                        class::BUILDING,
                        id,
                        refl,
                        [200, 200, 200],
                    );
                    let rail = side.at(sc, o - 1.175);
                    self.push(
                        Shape::obox(
                            V3::new(rail[0], rail[1], fz + 0.55),
                            V3::new(bay * 0.7, 0.05, 1.0),
                            y,
                        ),
                        class::BUILDING,
                        id,
                        refl,
                        [60, 60, 60],
                    );
                }
                floor += 1;
            }
        }
        // Roof: a setback storey on some buildings, a pitched stack on small houses.
        if self.preset.style == Style::Suburb {
            for (k, f) in [0.8f32, 0.55, 0.3].iter().enumerate() {
                let rc = side.at(s0 + w * 0.5, o + core_o + d * 0.5);
                self.push(
                    Shape::obox(
                        V3::new(rc[0], rc[1], z + h + 0.5 * k as f32 + 0.25),
                        V3::new(w * (0.5 + 0.5 * f), d * f, 0.5),
                        y,
                    ),
                    class::BUILDING,
                    id,
                    0.2,
                    [150, 60, 50],
                );
            }
        } else if h > 10.0 && self.rng.random_bool(0.3) {
            let rc = side.at(s0 + w * 0.5, o + core_o + d * 0.6);
            self.push(
                Shape::obox(
                    V3::new(rc[0], rc[1], z + h + 1.5),
                    V3::new(w * 0.6, d * 0.5, 3.0),
                    y,
                ),
                class::BUILDING,
                id,
                refl,
                c,
            );
        }
        true
    }

    fn parked_cars(&mut self, road: &Road, side: &Side, occupancy: f32) {
        let len = road.length_m();
        let o = road.half_width_m + road.parking_m * 0.5;
        let mut s = self.rng.random_range(2.0..8.0f32);
        let change = self.preset.parked_change;
        while s < len - 3.0 {
            let shape = match self.rng.random_range(0..10) {
                0..=3 => CarShape::Sedan,
                4..=5 => CarShape::Hatchback,
                6..=8 => CarShape::Suv,
                _ => CarShape::Van,
            };
            let l = match shape {
                CarShape::Hatchback => 3.9,
                CarShape::Van => 5.8,
                _ => 4.7,
            };
            let park = self.rng.random_bool(occupancy as f64);
            let moved = self.rng.random_bool(change as f64);
            let replaced = self.rng.random_bool(0.5);
            let shift = self.rng.random_range(-1.5..1.5f32);
            let p = side.at(s + l * 0.5, o);
            let dyaw = self.rng.random_range(-0.03..0.03f32);
            let yaw = side.yaw + dyaw;
            if park {
                let centre_ok = self
                    .lookup
                    .nearest_road(p[0], p[1])
                    .is_some_and(|(_, d, _)| d > road.half_width_m - 0.1);
                if centre_ok && self.claim(side, s, s + l, o - 0.8, o + 0.8, &[1, 2]) {
                    let z = self.z(p);
                    let id = self.id();
                    let refl = self.rng.random_range(0.08..0.8f32);
                    let c = colour(&mut self.rng, 20, 230);
                    let mut prims = car_prims(p, z, yaw, shape, id, refl, c);
                    if moved {
                        prims.iter_mut().for_each(|q| q.drives = 0b01);
                    }
                    self.prims.extend(prims);
                    if moved && replaced {
                        // Another car parked here (shifted) during the query drive.
                        let id2 = self.id();
                        let q = side.at(s + l * 0.5 + shift, o);
                        let c2 = colour(&mut self.rng, 20, 230);
                        let mut prims = car_prims(q, z, yaw, CarShape::Sedan, id2, 0.5, c2);
                        prims.iter_mut().for_each(|q| q.drives = 0b10);
                        self.prims.extend(prims);
                    }
                }
            } else if moved && self.claim(side, s, s + l, o - 0.8, o + 0.8, &[1, 2]) {
                // Empty during mapping, a car parked here later.
                let z = self.z(p);
                let id = self.id();
                let c = colour(&mut self.rng, 20, 230);
                let mut prims = car_prims(p, z, yaw, shape, id, 0.4, c);
                prims.iter_mut().for_each(|q| q.drives = 0b10);
                self.prims.extend(prims);
            }
            s += l + self.rng.random_range(0.8..3.0f32);
        }
    }

    fn road_side(&mut self, road: &Road, side: &Side) {
        let len = road.length_m();
        let p = self.preset.clone();
        let paved = road.paved_half_m();
        let total = road.total_half_m();
        // Sidewalk slabs (curb 15 cm), skipping where they would cross a carriageway.
        let slab = 3.0f32;
        let n = (len / slab).ceil() as usize;
        for k in 0..n {
            let s0 = k as f32 * slab;
            let s1 = (s0 + slab).min(len);
            let corners = [
                side.at(s0, paved),
                side.at(s1, paved),
                side.at(s0, total),
                side.at(s1, total),
            ];
            if !corners
                .iter()
                .all(|&c| self.off_road(c) && self.occ.get(c[0], c[1]) != CORRIDOR)
            {
                continue;
            }
            let c = side.at((s0 + s1) * 0.5, (paved + total) * 0.5);
            let z = self.z(c);
            self.push(
                Shape::obox(
                    V3::new(c[0], c[1], z + 0.15 - 0.25),
                    V3::new(s1 - s0, total - paved, 0.5),
                    side.yaw,
                ),
                class::SIDEWALK,
                0,
                0.3,
                [150, 148, 140],
            );
        }
        // Street furniture near the curb.
        let (lamp_every, tree_p, tree_every) = match p.style {
            Style::Urban => (30.0, 0.55, 12.0),
            Style::Suburb => (40.0, 0.6, 14.0),
            Style::Campus => (35.0, 0.75, 11.0),
        };
        let mut s = self.rng.random_range(3.0..lamp_every);
        while s < len - 3.0 {
            let q = side.at(s, paved + 0.5);
            if self.claim_point(q, &[0, 2]) {
                self.lamp(q, side);
            }
            s += lamp_every + self.rng.random_range(-3.0..3.0f32);
        }
        let mut s = self.rng.random_range(2.0..tree_every);
        while s < len - 2.0 {
            if self.rng.random_bool(tree_p) {
                let q = side.at(s, paved + (total - paved).min(1.5) * 0.6 + 0.3);
                if self.claim_point(q, &[0, 2]) {
                    self.tree(q);
                }
            }
            s += tree_every + self.rng.random_range(-2.0..2.0f32);
        }
        let mut s = self.rng.random_range(5.0..25.0f32);
        while s < len - 3.0 {
            let r = self.rng.random_range(0.0..1.0f32);
            let q = side.at(s, paved + 0.3);
            if r < 0.25 {
                if self.claim_point(q, &[0, 2]) {
                    self.sign(q, side);
                }
            } else if r < 0.45 && self.claim_point(q, &[0, 2]) {
                self.utility_pole(q);
            }
            s += self.rng.random_range(15.0..35.0f32);
        }
        if p.style != Style::Suburb && len > 40.0 && self.rng.random_bool(0.35) {
            let s = self.rng.random_range(10.0..len - 10.0);
            let o = total - 1.0;
            if self.claim(side, s - 2.2, s + 2.2, o - 0.9, o + 0.9, &[2]) {
                self.shelter(side, s, o);
            }
        }
        let occupancy = match p.style {
            Style::Urban => 0.7,
            Style::Suburb => 0.35,
            Style::Campus => 0.5,
        };
        if road.parking_m > 0.0 {
            self.parked_cars(road, side, occupancy);
        }
        // Frontage.
        match p.style {
            Style::Urban => {
                let mut s = self.rng.random_range(0.0..4.0f32);
                while s < len {
                    let w = self.rng.random_range(10.0..30.0f32);
                    let d = self.rng.random_range(12.0..22.0f32);
                    let h = self.rng.random_range(8.0..28.0f32);
                    let set = if self.rng.random_bool(0.6) {
                        0.3
                    } else {
                        self.rng.random_range(1.0..4.0f32)
                    };
                    let w_fit = w.min(len - s);
                    if w_fit > 6.0 && !self.building(side, s, total + set, w_fit, d, h) {
                        let _ = self.building(side, s, total + set, w_fit * 0.5, d, h);
                    }
                    s += w_fit;
                    let gap = if self.rng.random_bool(0.4) {
                        0.0
                    } else {
                        self.rng.random_range(1.5..6.0f32)
                    };
                    if gap > 1.4 && self.rng.random_bool(0.6) {
                        let kind = self.rng.random_range(0..3u8);
                        self.barrier(side, s + 0.2, s + gap - 0.2, total + 0.8, kind);
                    }
                    s += gap + 0.2;
                }
            }
            Style::Suburb => {
                let mut s = self.rng.random_range(2.0..8.0f32);
                while s < len - 8.0 {
                    let w = self.rng.random_range(8.0..13.0f32).min(len - s);
                    let d = self.rng.random_range(8.0..12.0f32);
                    let h = self.rng.random_range(5.5..8.0f32);
                    let set = self.rng.random_range(4.0..8.0f32);
                    let lot = w + self.rng.random_range(5.0..12.0f32);
                    let built = self.building(side, s, total + set, w, d, h);
                    if built {
                        let kind = match self.rng.random_range(0..10) {
                            0..=4 => Some(2u8),
                            5..=7 => Some(0u8),
                            _ => None,
                        };
                        if let Some(kind) = kind {
                            // Front boundary with a 3 m gap for the driveway.
                            self.barrier(side, s - 2.0, s + lot - 5.5, total + 0.6, kind);
                        }
                        for _ in 0..self.rng.random_range(0..4) {
                            let q = side.at(
                                s + self.rng.random_range(0.0..lot),
                                total + self.rng.random_range(1.8..set),
                            );
                            if self.claim_point(q, &[0]) {
                                self.bush(q);
                            }
                        }
                        if self.rng.random_bool(0.5) {
                            let q = side.at(s + lot - 2.5, total + set + d * 0.7);
                            if self.claim_point(q, &[0]) {
                                self.tree(q);
                            }
                        }
                    }
                    s += lot;
                }
            }
            Style::Campus => {
                let mut s = self.rng.random_range(0.0..10.0f32);
                while s < len - 10.0 {
                    if self.rng.random_bool(0.4) {
                        let w = self.rng.random_range(30.0..60.0f32).min(len - s);
                        let d = self.rng.random_range(18.0..35.0f32);
                        let h = self.rng.random_range(10.0..20.0f32);
                        let set = self.rng.random_range(10.0..22.0f32);
                        if w > 15.0 {
                            self.building(side, s, total + set, w, d, h);
                        }
                        s += w + self.rng.random_range(5.0..15.0f32);
                    } else {
                        // Lawn with a group of trees and bushes.
                        let span = self.rng.random_range(25.0..50.0f32);
                        let trees = self.rng.random_range(2..8);
                        for _ in 0..trees {
                            let q = side.at(
                                s + self.rng.random_range(0.0..span),
                                total + self.rng.random_range(4.0..30.0f32),
                            );
                            if self.claim_point(q, &[0]) {
                                self.tree(q);
                            }
                        }
                        for _ in 0..self.rng.random_range(0..5) {
                            let q = side.at(
                                s + self.rng.random_range(0.0..span),
                                total + self.rng.random_range(1.5..15.0f32),
                            );
                            if self.claim_point(q, &[0]) {
                                self.bush(q);
                            }
                        }
                        if self.rng.random_bool(0.2) {
                            self.barrier(side, s, s + span * 0.6, total + 1.0, 2);
                        }
                        s += span;
                    }
                }
            }
        }
    }
}

fn preset_salt(name: &str) -> u64 {
    // FNV-1a.
    name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// A ChaCha8 generator for one purpose of one world.
pub fn rng_for(seed: u64, preset: &str, purpose: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(
        seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ preset_salt(preset)
            ^ purpose.wrapping_mul(0xD6E8_FEB8_6659_FD93),
    )
}

/// Random gentle ground for a seed (slopes below about 5 %).
pub fn random_ground(rng: &mut ChaCha8Rng, style: Style) -> Ground {
    let flat = if style == Style::Campus { 0.5 } else { 1.0 };
    let lx = rng.random_range(200.0..500.0f32);
    let ly = rng.random_range(200.0..500.0f32);
    Ground {
        z0: 0.0,
        slope_x: rng.random_range(-0.01..0.01f32) * flat,
        slope_y: rng.random_range(-0.01..0.01f32) * flat,
        amp_m: rng.random_range(0.3..1.2f32) * flat,
        kx: std::f32::consts::TAU / lx,
        ky: std::f32::consts::TAU / ly,
        phase_x: rng.random_range(0.0..std::f32::consts::TAU),
        phase_y: rng.random_range(0.0..std::f32::consts::TAU),
    }
}

/// Generates the static world around `roads`.
/// Generates the static world around `roads`, keeping the corridors of the drive
/// paths (`paths`, xy polylines) free of objects.
pub fn generate(
    preset: &Preset,
    seed: u64,
    roads: Vec<Road>,
    paths: &[&[[f32; 2]]],
) -> Result<(World, u32), SimError> {
    let mut rng = rng_for(seed, preset.name, 1);
    let ground = random_ground(&mut rng, preset.style);
    let lookup = World::new(Vec::new(), ground.clone(), roads.clone());
    let margin = 60.0;
    let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
    for r in &roads {
        for p in [r.a, r.b] {
            x0 = x0.min(p[0]);
            y0 = y0.min(p[1]);
            x1 = x1.max(p[0]);
            y1 = y1.max(p[1]);
        }
    }
    if roads.is_empty() {
        return Err(SimError::Layout("no roads to build a world around".into()));
    }
    let (x0, y0) = (x0 - margin, y0 - margin);
    let nx = ((x1 + margin - x0).ceil() as usize).max(1);
    let ny = ((y1 + margin - y0).ceil() as usize).max(1);
    if nx * ny > 40_000_000 {
        return Err(SimError::Layout(format!(
            "world of {nx} x {ny} m is too large (scale too big?)"
        )));
    }
    let mut cells = vec![0u8; nx * ny];
    for iy in 0..ny {
        for ix in 0..nx {
            let (x, y) = (x0 + ix as f32 + 0.5, y0 + iy as f32 + 0.5);
            if let Some((i, d, _)) = lookup.nearest_road(x, y) {
                let r = &roads[i];
                if d < r.paved_half_m() {
                    cells[iy * nx + ix] = 1;
                } else if d < r.total_half_m() + 0.5 {
                    cells[iy * nx + ix] = 2;
                }
            }
        }
    }
    // Drive corridors (where smoothed corners leave the lanes): nothing is placed there.
    let corridor_m = 2.5f32;
    for path in paths {
        for q in path.iter() {
            let r = corridor_m.ceil() as i64;
            let (cx, cy) = ((q[0] - x0).floor() as i64, (q[1] - y0).floor() as i64);
            for dy in -r..=r {
                for dx in -r..=r {
                    let (ix, iy) = (cx + dx, cy + dy);
                    if ix < 0 || iy < 0 || ix >= nx as i64 || iy >= ny as i64 {
                        continue;
                    }
                    let (px, py) = (x0 + ix as f32 + 0.5, y0 + iy as f32 + 0.5);
                    if (px - q[0]).hypot(py - q[1]) <= corridor_m + 0.71 {
                        cells[iy as usize * nx + ix as usize] = CORRIDOR;
                    }
                }
            }
        }
    }
    let mut g = Gen {
        rng,
        preset,
        lookup,
        occ: Occupancy {
            x0,
            y0,
            nx,
            ny,
            cells,
        },
        prims: Vec::new(),
        next_id: 0,
    };
    for r in &roads {
        let len = r.length_m();
        if len < 1.0 {
            continue;
        }
        let dir = [(r.b[0] - r.a[0]) / len, (r.b[1] - r.a[1]) / len];
        for sign in [1.0f32, -1.0] {
            // Right side of the road (sign 1), then the left side.
            let out = [dir[1] * sign, -dir[0] * sign];
            let side = Side {
                a: r.a,
                dir,
                out,
                yaw: dir[1].atan2(dir[0]),
            };
            g.road_side(r, &side);
        }
        if g.next_id > MAX_INSTANCE / 2 {
            return Err(SimError::Layout(format!(
                "more than {} objects: the world is too large for 16-bit instance ids",
                MAX_INSTANCE / 2
            )));
        }
    }
    let n = g.next_id;
    Ok((World::new(g.prims, ground, roads), n))
}

/// A moving actor of one drive.
#[derive(Debug, Clone, PartialEq)]
pub struct Actor {
    /// Instance id.
    pub instance: u32,
    /// Car or person.
    pub car: Option<CarShape>,
    /// Path start.
    pub a: [f32; 2],
    /// Path end.
    pub b: [f32; 2],
    /// Speed, m/s.
    pub speed_mps: f32,
    /// Phase, metres along the path at t = 0.
    pub phase_m: f32,
    /// Back and forth (pedestrians) or wrapping (cars).
    pub bounce: bool,
    /// Reflectance.
    pub reflectance: f32,
    /// Colour.
    pub colour: [u8; 3],
}

impl Actor {
    /// The actor at time `t_s`.
    pub fn at(&self, ground: &Ground, t_s: f64) -> DynObject {
        let len = (self.b[0] - self.a[0])
            .hypot(self.b[1] - self.a[1])
            .max(1e-3) as f64;
        let mut d = (self.phase_m as f64 + self.speed_mps as f64 * t_s)
            .rem_euclid(if self.bounce { 2.0 * len } else { len });
        let mut dir = [
            (self.b[0] - self.a[0]) / len as f32,
            (self.b[1] - self.a[1]) / len as f32,
        ];
        if self.bounce && d > len {
            d = 2.0 * len - d;
            dir = [-dir[0], -dir[1]];
        }
        let u = (d / len) as f32;
        let p = [
            self.a[0] + u * (self.b[0] - self.a[0]),
            self.a[1] + u * (self.b[1] - self.a[1]),
        ];
        let z = ground.height(p[0], p[1]);
        let (prims, radius) = match self.car {
            Some(shape) => (
                car_prims(
                    p,
                    z,
                    dir[1].atan2(dir[0]),
                    shape,
                    self.instance,
                    self.reflectance,
                    self.colour,
                ),
                3.5,
            ),
            None => (person_prims(p, z + 0.15, self.instance, self.colour), 1.2),
        };
        DynObject {
            prims,
            centre: V3::new(p[0], p[1], z + 1.0),
            radius,
        }
    }
}

/// The moving cars and pedestrians of drive `drive`, on the roads near the route.
pub fn actors(
    preset: &Preset,
    seed: u64,
    roads: &[Road],
    drive: usize,
    first_id: u32,
) -> Vec<Actor> {
    let mut rng = rng_for(seed, preset.name, 100 + drive as u64);
    let total: f32 = roads.iter().map(|r| r.length_m()).sum();
    let n_cars = (total / 100.0 * preset.moving_cars_per_100m).round() as usize;
    let n_peds = (total / 100.0 * preset.pedestrians_per_100m).round() as usize;
    let mut out = Vec::new();
    if roads.is_empty() {
        return out;
    }
    for (id, k) in (first_id..).zip(0..n_cars + n_peds) {
        let r = &roads[rng.random_range(0..roads.len())];
        let len = r.length_m().max(1.0);
        let dir = [(r.b[0] - r.a[0]) / len, (r.b[1] - r.a[1]) / len];
        let right = [dir[1], -dir[0]];
        let forward = rng.random_bool(0.5);
        let car = k < n_cars;
        let offset = if car {
            (rng.random_range(0..r.lanes_per_dir) as f32 + 0.5) * r.lane_m
        } else {
            r.paved_half_m() + r.sidewalk_m * rng.random_range(0.3..0.7f32)
        };
        let side = if forward { 1.0 } else { -1.0 };
        let a = [
            r.a[0] + right[0] * offset * side,
            r.a[1] + right[1] * offset * side,
        ];
        let b = [
            r.b[0] + right[0] * offset * side,
            r.b[1] + right[1] * offset * side,
        ];
        let (a, b) = if forward { (a, b) } else { (b, a) };
        let shape = match rng.random_range(0..4) {
            0 => CarShape::Sedan,
            1 => CarShape::Hatchback,
            2 => CarShape::Suv,
            _ => CarShape::Van,
        };
        out.push(Actor {
            instance: id,
            car: car.then_some(shape),
            a,
            b,
            speed_mps: if car {
                rng.random_range(4.0..11.0)
            } else {
                rng.random_range(0.9..1.6)
            },
            phase_m: rng.random_range(0.0..len),
            bounce: !car,
            reflectance: rng.random_range(0.1..0.8),
            colour: colour(&mut rng, 20, 230),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::presets::grid_layout;
    use std::collections::{BTreeMap, BTreeSet};

    #[test]
    fn urban_world_has_objects_of_every_kind() {
        let p = Preset::by_name("urban-loop").expect("preset");
        let layout = grid_layout(&p, 0.1);
        let roads: Vec<Road> = layout.roads.into_iter().take(6).collect();
        let road_len: f32 = roads.iter().map(|r| r.length_m()).sum();
        let (w, n) = generate(&p, 1, roads, &[]).expect("world");
        let mut per_class: BTreeMap<u16, BTreeSet<u32>> = BTreeMap::new();
        for pr in &w.prims {
            per_class.entry(pr.class).or_default().insert(pr.instance);
        }
        let count = |c: u16| per_class.get(&c).map_or(0, |s| s.len());
        eprintln!(
            "{road_len} m: {n} objects; {:?}",
            per_class
                .iter()
                .map(|(k, v)| (*k, v.len()))
                .collect::<Vec<_>>()
        );
        // Parked cars: about 0.7 per 6 m of each side of a street.
        assert!(
            count(class::CAR) as f32 > road_len / 100.0 * 10.0,
            "cars {}",
            count(class::CAR)
        );
        for c in [
            class::BUILDING,
            class::VEGETATION,
            class::TRUNK,
            class::POLE,
            class::TRAFFIC_SIGN,
        ] {
            assert!(count(c) > 0, "class {c}");
        }
        // Ids are 1..=n without gaps.
        let all: BTreeSet<u32> = w
            .prims
            .iter()
            .map(|p| p.instance)
            .filter(|i| *i > 0)
            .collect();
        assert_eq!(all.len() as u32, n);
        assert_eq!(all.iter().next_back().copied(), Some(n));
    }
}
