//! Presets: street layouts, drive routes and the parameters of each kind of world.

use super::drive::Piece;
use super::world::Road;

/// The character of a world.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// Dense blocks of buildings, parked cars, street furniture.
    Urban,
    /// Detached houses with yards, hedges and fences.
    Suburb,
    /// Open spaces, large buildings, much vegetation.
    Campus,
}

/// Parameters of a preset at scale 1.
#[derive(Debug, Clone, PartialEq)]
pub struct Preset {
    /// Name.
    pub name: &'static str,
    /// World style.
    pub style: Style,
    /// Width of the driven loop (x), metres.
    pub loop_w_m: f32,
    /// Height of the driven loop (y), metres.
    pub loop_h_m: f32,
    /// Block size along x.
    pub block_x_m: f32,
    /// Block size along y.
    pub block_y_m: f32,
    /// Mapping drive length.
    pub map_len_m: f32,
    /// Query drive length.
    pub query_len_m: f32,
    /// Lanes per direction.
    pub lanes_per_dir: u32,
    /// Lane width.
    pub lane_m: f32,
    /// Parking strip width.
    pub parking_m: f32,
    /// Sidewalk width.
    pub sidewalk_m: f32,
    /// Cruise speed.
    pub cruise_mps: f32,
    /// Fraction of parked cars that differ between the drives.
    pub parked_change: f32,
    /// Probability that a ray entering a crown returns, per drive.
    pub foliage: [f32; 2],
    /// Seconds between the start of the mapping and the query drive.
    pub query_delay_s: f64,
    /// Moving cars per 100 m of road near the route.
    pub moving_cars_per_100m: f32,
    /// Pedestrians per 100 m.
    pub pedestrians_per_100m: f32,
}

/// Names of the presets.
pub const PRESETS: [&str; 3] = ["urban-loop", "suburb", "campus-season"];

impl Preset {
    /// A preset by name.
    pub fn by_name(name: &str) -> Option<Preset> {
        Some(match name {
            "urban-loop" => Preset {
                name: "urban-loop",
                style: Style::Urban,
                loop_w_m: 300.0,
                loop_h_m: 200.0,
                block_x_m: 100.0,
                block_y_m: 100.0,
                map_len_m: 1000.0,
                query_len_m: 500.0,
                lanes_per_dir: 2,
                lane_m: 3.25,
                parking_m: 2.2,
                sidewalk_m: 2.5,
                cruise_mps: 10.0,
                parked_change: 0.2,
                foliage: [0.7, 0.7],
                query_delay_s: 3600.0,
                moving_cars_per_100m: 0.8,
                pedestrians_per_100m: 1.5,
            },
            "suburb" => Preset {
                name: "suburb",
                style: Style::Suburb,
                loop_w_m: 280.0,
                loop_h_m: 160.0,
                block_x_m: 70.0,
                block_y_m: 80.0,
                map_len_m: 800.0,
                query_len_m: 400.0,
                lanes_per_dir: 1,
                lane_m: 3.5,
                parking_m: 2.2,
                sidewalk_m: 2.0,
                cruise_mps: 8.5,
                parked_change: 0.3,
                foliage: [0.7, 0.6],
                query_delay_s: 86400.0,
                moving_cars_per_100m: 0.4,
                pedestrians_per_100m: 0.5,
            },
            "campus-season" => Preset {
                name: "campus-season",
                style: Style::Campus,
                loop_w_m: 250.0,
                loop_h_m: 200.0,
                block_x_m: 125.0,
                block_y_m: 100.0,
                map_len_m: 800.0,
                query_len_m: 400.0,
                lanes_per_dir: 1,
                lane_m: 3.5,
                parking_m: 2.5,
                sidewalk_m: 3.0,
                cruise_mps: 7.0,
                parked_change: 0.6,
                foliage: [0.8, 0.3],
                query_delay_s: 120.0 * 86400.0,
                moving_cars_per_100m: 0.3,
                pedestrians_per_100m: 2.0,
            },
            _ => return None,
        })
    }

    /// Offset of the mapping lane right of the centreline (outermost lane).
    pub fn map_lane_m(&self) -> f32 {
        (self.lanes_per_dir as f32 - 0.5) * self.lane_m
    }

    /// Offset of the other lane used by the query drive: the neighbouring lane with two
    /// lanes per direction, else 3 m towards the centre line (2–4 m from the mapping lane).
    pub fn alt_lane_m(&self) -> f32 {
        if self.lanes_per_dir >= 2 {
            self.map_lane_m() - self.lane_m
        } else {
            self.map_lane_m() - 3.0
        }
    }

    /// A road with this preset's cross-section.
    pub fn road(&self, a: [f32; 2], b: [f32; 2]) -> Road {
        Road {
            a,
            b,
            half_width_m: self.lanes_per_dir as f32 * self.lane_m,
            parking_m: self.parking_m,
            sidewalk_m: self.sidewalk_m,
            lanes_per_dir: self.lanes_per_dir,
            lane_m: self.lane_m,
        }
    }
}

/// The street layout of a preset: roads, the loop centreline, and the drive pieces.
#[derive(Debug, Clone)]
pub struct Layout {
    /// Road segments.
    pub roads: Vec<Road>,
    /// Closed centreline the drives follow (polyline vertices; first = last omitted).
    pub centreline: Vec<[f32; 2]>,
    /// Whether the centreline is a closed loop.
    pub closed: bool,
    /// Mapping drive pieces.
    pub map_pieces: Vec<Piece>,
    /// Query drive pieces.
    pub query_pieces: Vec<Piece>,
}

/// Builds a grid of streets around a rectangular loop and the drives over it.
pub fn grid_layout(p: &Preset, scale: f32) -> Layout {
    let grow = scale.max(1.0);
    let nx = ((p.loop_w_m * grow / p.block_x_m).round() as i32).max(1);
    let ny = ((p.loop_h_m * grow / p.block_y_m).round() as i32).max(1);
    let (bx, by) = (p.block_x_m, p.block_y_m);
    let (w, h) = (nx as f32 * bx, ny as f32 * by);
    // One extra row of blocks around the loop so the loop is not the edge of the world.
    let mut roads = Vec::new();
    for j in -1..=ny + 1 {
        for i in -1..=nx {
            roads.push(p.road(
                [i as f32 * bx, j as f32 * by],
                [(i + 1) as f32 * bx, j as f32 * by],
            ));
        }
    }
    for i in -1..=nx + 1 {
        for j in -1..=ny {
            roads.push(p.road(
                [i as f32 * bx, j as f32 * by],
                [i as f32 * bx, (j + 1) as f32 * by],
            ));
        }
    }
    // Counter-clockwise loop starting at the origin heading +x (right side = outside).
    let centreline = vec![[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]];
    let perimeter = 2.0 * (w + h);
    let map_len = p.map_len_m * scale;
    let start = (bx * 0.3).min(perimeter);
    let lane = p.map_lane_m();
    let alt = p.alt_lane_m();
    let map_pieces = vec![Piece {
        s0: start,
        s1: start + map_len,
        offset_m: lane,
    }];
    // Query: a third in the other lane, a third in the same lane, then a U-turn and a
    // third back over the same street in the opposite direction.
    let q = p.query_len_m * scale / 3.0;
    let qs = start + map_len * 0.25;
    let query_pieces = query_pieces(qs, q, lane, alt);
    Layout {
        roads,
        centreline,
        closed: true,
        map_pieces,
        query_pieces,
    }
}

/// A layout along a given xy trajectory (from a KITTI poses file): one road along it,
/// mapping drive over the whole trajectory (times `scale`), query over its first half in
/// the other lane and partly in the opposite direction.
pub fn trajectory_layout(p: &Preset, xy: &[[f32; 2]], scale: f32) -> Layout {
    // Resample at ~10 m.
    let mut pts: Vec<[f32; 2]> = Vec::new();
    for q in xy {
        if pts
            .last()
            .is_none_or(|l: &[f32; 2]| (q[0] - l[0]).hypot(q[1] - l[1]) >= 10.0)
        {
            pts.push(*q);
        }
    }
    if let (Some(l), Some(q)) = (pts.last().copied(), xy.last())
        && (q[0] - l[0]).hypot(q[1] - l[1]) > 1.0
    {
        pts.push(*q);
    }
    let mut len = 0.0;
    for w in pts.windows(2) {
        len += (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]);
    }
    let map_len = (len * scale.min(1.0)).max(1.0);
    let roads = pts.windows(2).map(|w| p.road(w[0], w[1])).collect();
    let lane = p.map_lane_m();
    let alt = p.alt_lane_m();
    let q = map_len * 0.5 / 3.0;
    let s = map_len * 0.1;
    Layout {
        roads,
        centreline: pts,
        closed: false,
        map_pieces: vec![Piece {
            s0: 0.0,
            s1: map_len,
            offset_m: lane,
        }],
        query_pieces: query_pieces(s, q, lane, alt),
    }
}

/// The query drive from arc length `s`: `q` metres in the other lane, `q` in the mapping
/// lane, a U-turn, and back over that stretch in the opposite direction.
fn query_pieces(s: f32, q: f32, lane: f32, alt: f32) -> Vec<Piece> {
    vec![
        Piece {
            s0: s,
            s1: s + q,
            offset_m: alt,
        },
        Piece {
            s0: s + q,
            s1: s + 2.0 * q,
            offset_m: lane,
        },
        Piece {
            s0: s + 2.0 * q,
            s1: s + q,
            offset_m: lane,
        },
    ]
}
