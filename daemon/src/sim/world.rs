//! The simulated world: primitives with classes, instance ids and materials, the road
//! network, the ground, and ray casting over a uniform 2-D grid.

use super::geometry::{Ground, Ray, Shape, V3};

/// SemanticKITTI class ids used by the simulator.
pub mod class {
    /// Car (parked or moving).
    pub const CAR: u16 = 10;
    /// Person.
    pub const PERSON: u16 = 30;
    /// Road.
    pub const ROAD: u16 = 40;
    /// Parking strip.
    pub const PARKING: u16 = 44;
    /// Sidewalk.
    pub const SIDEWALK: u16 = 48;
    /// Other ground (plazas, paths).
    pub const OTHER_GROUND: u16 = 49;
    /// Building.
    pub const BUILDING: u16 = 50;
    /// Fence.
    pub const FENCE: u16 = 51;
    /// Other structure (walls, bus shelters).
    pub const OTHER_STRUCTURE: u16 = 52;
    /// Vegetation (crowns, hedges, bushes).
    pub const VEGETATION: u16 = 70;
    /// Trunk.
    pub const TRUNK: u16 = 71;
    /// Terrain (grass, soil).
    pub const TERRAIN: u16 = 72;
    /// Pole.
    pub const POLE: u16 = 80;
    /// Traffic sign.
    pub const TRAFFIC_SIGN: u16 = 81;
}

/// Classes counted as ground.
pub const GROUND_CLASSES: [u16; 5] = [
    class::ROAD,
    class::PARKING,
    class::SIDEWALK,
    class::OTHER_GROUND,
    class::TERRAIN,
];

/// One primitive of an object.
#[derive(Debug, Clone, PartialEq)]
pub struct Prim {
    /// Geometry.
    pub shape: Shape,
    /// SemanticKITTI class.
    pub class: u16,
    /// Instance id (0 for stuff); shared by all primitives of one object.
    pub instance: u32,
    /// Material reflectance, 0..1.
    pub reflectance: f32,
    /// Probability that a ray entering the volume returns from it, per drive
    /// (1 = solid; below 1 = porous: a fence mesh or glass, whose returns scatter
    /// inside its front half; for `foliage`, the probability per metre, see there).
    pub hit_prob: [f32; 2],
    /// Foliage (crowns, bushes, hedges): leaves grow in clumps, modelled as a lattice
    /// of cubes of edge [`FOLIAGE_CLUMP_M`] of which each holds leaves with the
    /// probability that a path of that length returns at `hit_prob` per metre (exact
    /// for a ray along a lattice axis; an oblique ray crosses more cubes per metre and
    /// returns a little sooner). Drawn once per cube and primitive, so the clumps are
    /// the same in both drives and for the camera. A ray returns where it enters the
    /// first leafy cube and passes through when it meets none. Neighbouring rays thus
    /// hit one clump at nearby depths, and grazing rays mostly pass, as in real scans
    /// of trees.
    pub foliage: bool,
    /// Bit `d` set: the primitive exists during drive `d`.
    pub drives: u8,
    /// Base colour for the camera.
    pub colour: [u8; 3],
}

impl Prim {
    /// A solid primitive present in both drives.
    pub fn solid(
        shape: Shape,
        class: u16,
        instance: u32,
        reflectance: f32,
        colour: [u8; 3],
    ) -> Prim {
        Prim {
            shape,
            class,
            instance,
            reflectance,
            hit_prob: [1.0, 1.0],
            foliage: false,
            drives: 0b11,
            colour,
        }
    }
}

/// A road segment with its cross-section (carriageway, parking strip, sidewalk).
#[derive(Debug, Clone, PartialEq)]
pub struct Road {
    /// Start of the centreline.
    pub a: [f32; 2],
    /// End of the centreline.
    pub b: [f32; 2],
    /// Half width of the carriageway, metres.
    pub half_width_m: f32,
    /// Width of the parking strip on each side (0 = none).
    pub parking_m: f32,
    /// Width of the sidewalk on each side.
    pub sidewalk_m: f32,
    /// Lanes per direction.
    pub lanes_per_dir: u32,
    /// Lane width.
    pub lane_m: f32,
}

impl Road {
    /// Distance from (x, y) to the centreline and the position along it (0..1).
    #[inline]
    pub fn distance(&self, x: f32, y: f32) -> (f32, f32) {
        let dx = self.b[0] - self.a[0];
        let dy = self.b[1] - self.a[1];
        let l2 = dx * dx + dy * dy;
        let u = if l2 > 0.0 {
            (((x - self.a[0]) * dx + (y - self.a[1]) * dy) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let px = self.a[0] + u * dx - x;
        let py = self.a[1] + u * dy - y;
        ((px * px + py * py).sqrt(), u)
    }
    /// Half width of carriageway and parking.
    pub fn paved_half_m(&self) -> f32 {
        self.half_width_m + self.parking_m
    }
    /// Half width including the sidewalks.
    pub fn total_half_m(&self) -> f32 {
        self.half_width_m + self.parking_m + self.sidewalk_m
    }
    /// Length of the segment.
    pub fn length_m(&self) -> f32 {
        (self.b[0] - self.a[0]).hypot(self.b[1] - self.a[1])
    }
}

/// A uniform 2-D grid of index lists (compressed rows).
#[derive(Debug, Clone, Default)]
struct Grid {
    x0: f32,
    y0: f32,
    cell_m: f32,
    nx: usize,
    ny: usize,
    starts: Vec<u32>,
    items: Vec<u32>,
    zmax: Vec<f32>,
}

impl Grid {
    fn build(boxes: &[(V3, V3)], x0: f32, y0: f32, x1: f32, y1: f32, cell_m: f32) -> Grid {
        let nx = (((x1 - x0) / cell_m).ceil() as usize).max(1);
        let ny = (((y1 - y0) / cell_m).ceil() as usize).max(1);
        let mut counts = vec![0u32; nx * ny];
        let mut zmax = vec![f32::NEG_INFINITY; nx * ny];
        let range = |lo: V3, hi: V3| {
            let ix0 = (((lo.x - x0) / cell_m).floor().max(0.0) as usize).min(nx - 1);
            let ix1 = (((hi.x - x0) / cell_m).floor().max(0.0) as usize).min(nx - 1);
            let iy0 = (((lo.y - y0) / cell_m).floor().max(0.0) as usize).min(ny - 1);
            let iy1 = (((hi.y - y0) / cell_m).floor().max(0.0) as usize).min(ny - 1);
            (ix0, ix1, iy0, iy1)
        };
        for &(lo, hi) in boxes {
            let (ix0, ix1, iy0, iy1) = range(lo, hi);
            for iy in iy0..=iy1 {
                for ix in ix0..=ix1 {
                    counts[iy * nx + ix] += 1;
                    zmax[iy * nx + ix] = zmax[iy * nx + ix].max(hi.z);
                }
            }
        }
        let mut starts = vec![0u32; nx * ny + 1];
        for i in 0..nx * ny {
            starts[i + 1] = starts[i] + counts[i];
        }
        let mut fill = starts.clone();
        let mut items = vec![0u32; starts[nx * ny] as usize];
        for (k, &(lo, hi)) in boxes.iter().enumerate() {
            let (ix0, ix1, iy0, iy1) = range(lo, hi);
            for iy in iy0..=iy1 {
                for ix in ix0..=ix1 {
                    let c = iy * nx + ix;
                    items[fill[c] as usize] = k as u32;
                    fill[c] += 1;
                }
            }
        }
        Grid {
            x0,
            y0,
            cell_m,
            nx,
            ny,
            starts,
            items,
            zmax,
        }
    }

    fn cell_items(&self, c: usize) -> &[u32] {
        &self.items[self.starts[c] as usize..self.starts[c + 1] as usize]
    }

    fn cell_of(&self, x: f32, y: f32) -> Option<usize> {
        let fx = (x - self.x0) / self.cell_m;
        let fy = (y - self.y0) / self.cell_m;
        if fx < 0.0 || fy < 0.0 {
            return None;
        }
        let (ix, iy) = (fx as usize, fy as usize);
        (ix < self.nx && iy < self.ny).then_some(iy * self.nx + ix)
    }
}

/// What a ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HitKind {
    /// The ground height field.
    Ground,
    /// A static primitive (index into [`World::prims`]).
    Static(u32),
    /// A dynamic primitive (index into the per-scan list).
    Dynamic(u32),
}

/// A ray hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance along the ray.
    pub t: f32,
    /// What was hit.
    pub kind: HitKind,
}

/// Surface properties at a hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Surface {
    /// SemanticKITTI class.
    pub class: u16,
    /// Instance id.
    pub instance: u32,
    /// Reflectance.
    pub reflectance: f32,
    /// Unit normal.
    pub normal: V3,
    /// Base colour.
    pub colour: [u8; 3],
}

/// Per-ray scratch: a mailbox so that a primitive spanning several cells is tested once.
#[derive(Debug, Clone, Default)]
pub struct Scratch {
    stamp: Vec<u32>,
    ray: u32,
}

impl Scratch {
    fn next(&mut self, n: usize) {
        if self.stamp.len() != n {
            self.stamp = vec![0; n];
            self.ray = 0;
        }
        self.ray = self.ray.wrapping_add(1);
        if self.ray == 0 {
            self.stamp.iter_mut().for_each(|s| *s = 0);
            self.ray = 1;
        }
    }
}

/// A dynamic object for one scan: its primitives and a bounding sphere.
#[derive(Debug, Clone, PartialEq)]
pub struct DynObject {
    /// Primitives.
    pub prims: Vec<Prim>,
    /// Bounding sphere centre.
    pub centre: V3,
    /// Bounding sphere radius.
    pub radius: f32,
}

/// A deterministic hash of a ray key and a primitive index to [0, 1).
#[inline]
pub fn hash01(key: u64, salt: u64) -> f32 {
    let mut z = key ^ salt.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 40) as f32 / (1u64 << 24) as f32
}

#[inline]
fn test_prim(p: &Prim, idx: u64, ray: &Ray, key: u64, drive: usize, t_best: f32) -> Option<f32> {
    if p.drives & (1 << drive) == 0 {
        return None;
    }
    let (t0, t1) = p.shape.intersect(ray, t_best)?;
    let hp = p.hit_prob[drive];
    if hp >= 1.0 {
        return (t0 < t_best).then_some(t0);
    }
    if p.foliage {
        return foliage_hit(idx, ray, t0, t1.min(t_best), hp);
    }
    let u = hash01(key, idx);
    if u >= hp {
        return None;
    }
    // Porous volume: the return comes from inside its front half.
    let t = t0 + (t1 - t0) * 0.5 * (u / hp);
    (t < t_best).then_some(t)
}

/// Edge of foliage's leaf clumps, metres (see [`Prim::foliage`]).
pub const FOLIAGE_CLUMP_M: f32 = 0.25;

/// Where `ray` (inside a foliage volume from `t0` to `t1`) enters its first leafy
/// clump: a 3-D DDA over the clump lattice (see [`Prim::foliage`]).
fn foliage_hit(idx: u64, ray: &Ray, t0: f32, t1: f32, hp: f32) -> Option<f32> {
    if hp <= 0.0 || t0 >= t1 {
        return None;
    }
    let q = 1.0 - (1.0 - hp.min(1.0)).powf(FOLIAGE_CLUMP_M);
    let inv = 1.0 / FOLIAGE_CLUMP_M;
    let o = [ray.o.x, ray.o.y, ray.o.z];
    let d = [ray.d.x, ray.d.y, ray.d.z];
    let mut cell = [0i64; 3];
    let mut step = [0i64; 3];
    let mut t_next = [f32::INFINITY; 3];
    let mut t_delta = [f32::INFINITY; 3];
    for a in 0..3 {
        let x = (o[a] + d[a] * t0) * inv;
        cell[a] = x.floor() as i64;
        if d[a] > 0.0 {
            step[a] = 1;
            t_next[a] = ((cell[a] + 1) as f32 * FOLIAGE_CLUMP_M - o[a]) / d[a];
            t_delta[a] = FOLIAGE_CLUMP_M / d[a];
        } else if d[a] < 0.0 {
            step[a] = -1;
            t_next[a] = (cell[a] as f32 * FOLIAGE_CLUMP_M - o[a]) / d[a];
            t_delta[a] = -FOLIAGE_CLUMP_M / d[a];
        }
    }
    let mut t = t0;
    // A chord of at most a few tens of clumps; the bound only guards float trouble.
    for _ in 0..4096 {
        let key = ((cell[0] as u64 & 0x1F_FFFF) << 42)
            | ((cell[1] as u64 & 0x1F_FFFF) << 21)
            | (cell[2] as u64 & 0x1F_FFFF);
        if hash01(key, idx) < q {
            return Some(t);
        }
        let a = if t_next[0] <= t_next[1] && t_next[0] <= t_next[2] {
            0
        } else if t_next[1] <= t_next[2] {
            1
        } else {
            2
        };
        t = t_next[a].max(t);
        if t >= t1 {
            return None;
        }
        cell[a] += step[a];
        t_next[a] += t_delta[a];
    }
    None
}

/// The static world.
#[derive(Debug, Clone)]
pub struct World {
    /// Static primitives.
    pub prims: Vec<Prim>,
    /// Ground height field.
    pub ground: Ground,
    /// Road network.
    pub roads: Vec<Road>,
    /// Ground reflectances: road, parking, terrain, other-ground.
    grid: Grid,
    road_grid: Grid,
    zmax_all: f32,
}

impl World {
    /// Builds the acceleration grids.
    pub fn new(prims: Vec<Prim>, ground: Ground, roads: Vec<Road>) -> World {
        let boxes: Vec<(V3, V3)> = prims.iter().map(|p| p.shape.bounds()).collect();
        let (mut lo, mut hi) = (
            V3::new(f32::INFINITY, f32::INFINITY, f32::INFINITY),
            V3::new(f32::NEG_INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY),
        );
        for &(a, b) in &boxes {
            lo = V3::new(lo.x.min(a.x), lo.y.min(a.y), lo.z.min(a.z));
            hi = V3::new(hi.x.max(b.x), hi.y.max(b.y), hi.z.max(b.z));
        }
        let road_boxes: Vec<(V3, V3)> = roads
            .iter()
            .map(|r| {
                let w = r.total_half_m() + 1.0;
                (
                    V3::new(r.a[0].min(r.b[0]) - w, r.a[1].min(r.b[1]) - w, 0.0),
                    V3::new(r.a[0].max(r.b[0]) + w, r.a[1].max(r.b[1]) + w, 0.0),
                )
            })
            .collect();
        for &(a, b) in &road_boxes {
            lo = V3::new(lo.x.min(a.x), lo.y.min(a.y), lo.z);
            hi = V3::new(hi.x.max(b.x), hi.y.max(b.y), hi.z);
        }
        if !lo.x.is_finite() {
            lo = V3::new(-1.0, -1.0, 0.0);
            hi = V3::new(1.0, 1.0, 0.0);
        }
        let grid = Grid::build(&boxes, lo.x, lo.y, hi.x + 1e-3, hi.y + 1e-3, 4.0);
        let road_grid = Grid::build(&road_boxes, lo.x, lo.y, hi.x + 1e-3, hi.y + 1e-3, 8.0);
        World {
            prims,
            ground,
            roads,
            grid,
            road_grid,
            zmax_all: hi.z.max(0.0),
        }
    }

    /// The nearest road to (x, y): `(index, distance to centreline, position 0..1)`.
    pub fn nearest_road(&self, x: f32, y: f32) -> Option<(usize, f32, f32)> {
        let c = self.road_grid.cell_of(x, y)?;
        let mut best: Option<(usize, f32, f32)> = None;
        for &i in self.road_grid.cell_items(c) {
            let (d, u) = self.roads[i as usize].distance(x, y);
            if best.is_none_or(|b| d < b.1) {
                best = Some((i as usize, d, u));
            }
        }
        best
    }

    /// Class and reflectance of the ground at (x, y): road (with lane markings),
    /// parking strip, or terrain.
    pub fn ground_material(&self, x: f32, y: f32) -> (u16, f32, [u8; 3]) {
        if let Some((i, d, u)) = self.nearest_road(x, y) {
            let r = &self.roads[i];
            if d < r.half_width_m {
                // Lane markings: dashed lines between lanes, solid edge lines.
                let lane = d / r.lane_m;
                let frac = lane - lane.round();
                let along = u * r.length_m();
                let on_line = (frac.abs() * r.lane_m) < 0.075;
                let edge = (r.half_width_m - d) < 0.3 && (r.half_width_m - d) > 0.15;
                let centre = lane.round() == 0.0;
                let dashed = (along / 3.0).floor() as i64 % 2 == 0;
                if edge || (on_line && (centre || dashed)) {
                    return (class::ROAD, 0.65, [200, 200, 190]);
                }
                return (class::ROAD, 0.12, [70, 70, 75]);
            }
            if d < r.paved_half_m() {
                return (class::PARKING, 0.15, [90, 88, 85]);
            }
            if d < r.total_half_m() + 0.05 {
                return (class::SIDEWALK, 0.3, [150, 148, 140]);
            }
        }
        (class::TERRAIN, 0.25, [80, 120, 60])
    }

    /// Surface at a hit point `p`.
    pub fn surface(&self, hit: Hit, p: V3, dynamic: &[&Prim]) -> Surface {
        match hit.kind {
            HitKind::Ground => {
                let (class, reflectance, colour) = self.ground_material(p.x, p.y);
                Surface {
                    class,
                    instance: 0,
                    reflectance,
                    normal: self.ground.normal(p.x, p.y),
                    colour,
                }
            }
            HitKind::Static(i) => {
                let pr = &self.prims[i as usize];
                Surface {
                    class: pr.class,
                    instance: pr.instance,
                    reflectance: pr.reflectance,
                    normal: pr.shape.normal(p),
                    colour: pr.colour,
                }
            }
            HitKind::Dynamic(i) => {
                let pr = dynamic[i as usize];
                Surface {
                    class: pr.class,
                    instance: pr.instance,
                    reflectance: pr.reflectance,
                    normal: pr.shape.normal(p),
                    colour: pr.colour,
                }
            }
        }
    }

    /// Casts a ray against the ground, the static primitives (those of `drive`) and the
    /// dynamic primitives; `key` decides porous volumes deterministically.
    pub fn cast(
        &self,
        ray: &Ray,
        t_max: f32,
        drive: usize,
        key: u64,
        dynamic: &[&Prim],
        scratch: &mut Scratch,
    ) -> Option<Hit> {
        let mut best_t = t_max;
        let mut best: Option<HitKind> = None;
        if let Some(t) = self.ground.intersect(ray, best_t) {
            best_t = t;
            best = Some(HitKind::Ground);
        }
        for (k, p) in dynamic.iter().enumerate() {
            if let Some(t) = test_prim(p, 1_000_000 + k as u64, ray, key, drive, best_t) {
                best_t = t;
                best = Some(HitKind::Dynamic(k as u32));
            }
        }
        scratch.next(self.prims.len());
        // 2-D DDA over the grid, from the ray origin to best_t.
        let g = &self.grid;
        let (dx, dy) = (ray.d.x, ray.d.y);
        let mut t_enter = 0.0f32;
        let mut fx = (ray.o.x - g.x0) / g.cell_m;
        let mut fy = (ray.o.y - g.y0) / g.cell_m;
        // Start outside the grid: advance to its boundary.
        let (gw, gh) = (g.nx as f32, g.ny as f32);
        if !(0.0..gw).contains(&fx) || !(0.0..gh).contains(&fy) {
            let (mut ta, mut tb) = (0.0f32, best_t);
            for (o, d, hi) in [(fx, dx, gw), (fy, dy, gh)] {
                let d = d / g.cell_m;
                if d.abs() < 1e-12 {
                    if o < 0.0 || o >= hi {
                        return best.map(|kind| Hit { t: best_t, kind });
                    }
                } else {
                    let a = (0.0 - o) / d;
                    let b = (hi - o) / d;
                    let (a, b) = if a < b { (a, b) } else { (b, a) };
                    ta = ta.max(a);
                    tb = tb.min(b);
                }
            }
            if ta > tb {
                return best.map(|kind| Hit { t: best_t, kind });
            }
            t_enter = ta + 1e-4;
            fx = (ray.o.x + dx * t_enter - g.x0) / g.cell_m;
            fy = (ray.o.y + dy * t_enter - g.y0) / g.cell_m;
        }
        let mut ix = (fx.max(0.0) as usize).min(g.nx - 1) as isize;
        let mut iy = (fy.max(0.0) as usize).min(g.ny - 1) as isize;
        let step_x: isize = if dx > 0.0 { 1 } else { -1 };
        let step_y: isize = if dy > 0.0 { 1 } else { -1 };
        let t_delta_x = if dx.abs() > 1e-12 {
            g.cell_m / dx.abs()
        } else {
            f32::INFINITY
        };
        let t_delta_y = if dy.abs() > 1e-12 {
            g.cell_m / dy.abs()
        } else {
            f32::INFINITY
        };
        let next_bx = g.x0 + (ix + (step_x > 0) as isize) as f32 * g.cell_m;
        let next_by = g.y0 + (iy + (step_y > 0) as isize) as f32 * g.cell_m;
        let mut t_max_x = if dx.abs() > 1e-12 {
            (next_bx - ray.o.x) / dx
        } else {
            f32::INFINITY
        };
        let mut t_max_y = if dy.abs() > 1e-12 {
            (next_by - ray.o.y) / dy
        } else {
            f32::INFINITY
        };
        let mut t_cell_in = t_enter;
        loop {
            if t_cell_in > best_t {
                break;
            }
            let t_cell_out = t_max_x.min(t_max_y);
            let c = iy as usize * g.nx + ix as usize;
            // Skip the cell when the ray passes above everything in it.
            let z_low = ray.o.z
                + ray.d.z
                    * if ray.d.z > 0.0 {
                        t_cell_in
                    } else {
                        t_cell_out.min(best_t)
                    };
            if z_low <= g.zmax[c] {
                for &pi in g.cell_items(c) {
                    let slot = &mut scratch.stamp[pi as usize];
                    if *slot == scratch.ray {
                        continue;
                    }
                    *slot = scratch.ray;
                    if let Some(t) =
                        test_prim(&self.prims[pi as usize], pi as u64, ray, key, drive, best_t)
                    {
                        best_t = t;
                        best = Some(HitKind::Static(pi));
                    }
                }
            }
            if best_t <= t_cell_out {
                break;
            }
            if ray.d.z > 0.0 && ray.o.z + ray.d.z * t_cell_out > self.zmax_all {
                break;
            }
            if t_max_x < t_max_y {
                ix += step_x;
                t_cell_in = t_max_x;
                t_max_x += t_delta_x;
            } else {
                iy += step_y;
                t_cell_in = t_max_y;
                t_max_y += t_delta_y;
            }
            if ix < 0 || iy < 0 || ix >= g.nx as isize || iy >= g.ny as isize {
                break;
            }
        }
        best.map(|kind| Hit { t: best_t, kind })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall_world() -> World {
        let prims = vec![
            Prim::solid(
                Shape::obox(V3::new(20.0, 0.0, 5.0), V3::new(1.0, 10.0, 10.0), 0.0),
                class::BUILDING,
                1,
                0.4,
                [1, 2, 3],
            ),
            Prim::solid(
                Shape::Cylinder {
                    cx: 10.0,
                    cy: 3.0,
                    z0: 0.0,
                    z1: 6.0,
                    r: 0.2,
                },
                class::POLE,
                2,
                0.3,
                [1, 2, 3],
            ),
        ];
        World::new(prims, Ground::flat(), Vec::new())
    }

    #[test]
    fn grid_cast_matches_brute_force() {
        let w = wall_world();
        let mut s = Scratch::default();
        let o = V3::new(0.0, 0.0, 1.73);
        let mut n_wall = 0;
        for k in 0..720 {
            let a = k as f32 * std::f32::consts::TAU / 720.0;
            for e in [-10.0f32, -2.0, 0.0, 3.0, 10.0] {
                let er = e.to_radians();
                let d = V3::new(er.cos() * a.cos(), er.cos() * a.sin(), er.sin());
                let ray = Ray { o, d };
                let fast = w.cast(&ray, 100.0, 0, k, &[], &mut s);
                // Brute force.
                let mut best: Option<(f32, HitKind)> = w
                    .ground
                    .intersect(&ray, 100.0)
                    .map(|t| (t, HitKind::Ground));
                for (i, p) in w.prims.iter().enumerate() {
                    if let Some((t0, _)) = p.shape.intersect(&ray, 100.0)
                        && best.is_none_or(|b| t0 < b.0)
                    {
                        best = Some((t0, HitKind::Static(i as u32)));
                    }
                }
                assert_eq!(fast.map(|h| h.kind), best.map(|b| b.1), "a={a} e={e}");
                if let (Some(f), Some(b)) = (fast, best) {
                    assert!((f.t - b.0).abs() < 1e-4);
                }
                if fast.map(|h| h.kind) == Some(HitKind::Static(0)) {
                    n_wall += 1;
                }
            }
        }
        assert!(n_wall > 50);
        // Straight ahead at sensor height: the wall's face at x = 19.5.
        let ray = Ray {
            o,
            d: V3::new(1.0, 0.0, 0.0),
        };
        let h = w.cast(&ray, 100.0, 0, 0, &[], &mut s).expect("wall");
        assert!((h.t - 19.5).abs() < 1e-4);
    }

    #[test]
    fn porous_volume_passes_some_rays_deterministically() {
        // A glass pane (porous, not foliage): about `hit_prob` of the rays return, from
        // its front half, the same for the same ray key.
        let mut glass = Prim::solid(
            Shape::obox(V3::new(10.0, 0.0, 1.73), V3::new(0.2, 4.0, 4.0), 0.0),
            class::OTHER_STRUCTURE,
            3,
            0.3,
            [0, 0, 0],
        );
        glass.hit_prob = [0.6, 0.2];
        let w = World::new(vec![glass], Ground::flat(), Vec::new());
        let mut s = Scratch::default();
        let ray = Ray {
            o: V3::new(0.0, 0.0, 1.73),
            d: V3::new(1.0, 0.0, 0.0),
        };
        for drive in 0..2 {
            let hits = (0..2000)
                .filter(|&k| w.cast(&ray, 100.0, drive, k, &[], &mut s).is_some())
                .count();
            let expect = [0.6, 0.2][drive] * 2000.0;
            assert!(
                (hits as f32 - expect).abs() < 120.0,
                "drive {drive}: {hits}"
            );
            for k in 0..50 {
                let a = w.cast(&ray, 100.0, drive, k, &[], &mut s);
                let b = w.cast(&ray, 100.0, drive, k, &[], &mut s);
                assert_eq!(a, b);
                if let Some(h) = a {
                    assert!((9.9..=10.0).contains(&h.t), "{}", h.t);
                }
            }
        }
    }

    #[test]
    fn foliage_returns_from_leaf_clumps_near_the_surface() {
        // A crown of radius 2 m at 10 m; leaf-on 0.6 per metre, leaf-off 0.2.
        let mut crown = Prim::solid(
            Shape::Ellipsoid {
                c: V3::new(10.0, 0.0, 2.23),
                r: V3::new(2.0, 2.0, 2.0),
            },
            class::VEGETATION,
            3,
            0.3,
            [0, 0, 0],
        );
        crown.hit_prob = [0.6, 0.2];
        crown.foliage = true;
        let w = World::new(vec![crown], Ground::flat(), Vec::new());
        let mut s = Scratch::default();
        // A fan of rays over the crown's central part (within 1 m of its axis at 10 m),
        // 1 cm apart at the crown: neighbours. Upwards, so a ray through it meets nothing.
        let rays: Vec<Vec<Ray>> = (0..100)
            .map(|j| {
                (0..200)
                    .map(|i| {
                        let (az, el) = (-0.1 + i as f32 * 0.001, j as f32 * 0.001);
                        Ray {
                            o: V3::new(0.0, 0.0, 1.73),
                            d: V3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()),
                        }
                    })
                    .collect()
            })
            .collect();
        let mut hits = [0usize; 2];
        let (mut pairs, mut same_depth, mut deeper) = (0usize, 0usize, 0.0f64);
        let n = 100 * 200;
        for row in &rays {
            let mut prev: Option<f32> = None;
            for ray in row {
                // The ray key does not matter for foliage: the clumps are fixed.
                let a = w.cast(ray, 100.0, 0, 1, &[], &mut s);
                assert_eq!(a, w.cast(ray, 100.0, 0, 99, &[], &mut s));
                let b = w.cast(ray, 100.0, 1, 1, &[], &mut s);
                let (t0, t1) = w.prims[0].shape.intersect(ray, 100.0).expect("inside");
                if let Some(h) = a {
                    hits[0] += 1;
                    assert!(h.t >= t0 - 1e-4 && h.t <= t1 + 1e-4);
                    deeper += (h.t - t0) as f64;
                    if let Some(p) = prev {
                        pairs += 1;
                        same_depth += usize::from((h.t - p).abs() < 0.05);
                    }
                }
                prev = a.map(|h| h.t);
                // The leaf-off clumps are some of the leaf-on ones: a ray that returns
                // leaf-off returns leaf-on too, no deeper.
                if let Some(hb) = b {
                    hits[1] += 1;
                    let ha = a.expect("a leaf-off return without a leaf-on one");
                    assert!(ha.t <= hb.t + 1e-5);
                }
            }
        }
        // Chords of 3.5-4 m: leaf-on rays nearly all return, leaf-off ones often pass.
        let (on, off) = (hits[0] as f64 / n as f64, hits[1] as f64 / n as f64);
        assert!(on > 0.9, "{on}");
        assert!(off > 0.3 && off < 0.9, "{off}");
        // Returns gather near the entry surface, and neighbours mostly share a clump.
        let mean_depth = deeper / hits[0] as f64;
        assert!(mean_depth < 1.0, "{mean_depth}");
        assert!(
            same_depth as f64 / pairs as f64 > 0.5,
            "{same_depth} of {pairs}"
        );
    }
}
