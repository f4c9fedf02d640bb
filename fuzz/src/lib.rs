//! Shared pieces of the fuzz targets (docs/RELIABILITY.md): the model under test, a byte reader that never fails
//! (an exhausted input reads as zeros), and the decoder of a fuzz input into scene instances.
#![forbid(unsafe_code)]

use std::sync::OnceLock;

use tpcn::{Kind, Point};

/// The model blob every core target runs: the shipped int8 model `models/default.tpcn`, embedded (the f32 path
/// was fuzzed with a converted `models/synthetic.safetensors` until it landed; docs/RELIABILITY.md).
pub fn model_blob() -> &'static [u8] {
    include_bytes!("../../models/default.tpcn")
}

/// The validated model of [`model_blob`].
pub fn model() -> &'static tpcn::Model<'static> {
    static MODEL: OnceLock<tpcn::Model<'static>> = OnceLock::new();
    loaded(&MODEL, model_blob())
}

/// The model of `blob`, validated once into `cell`.
fn loaded(cell: &'static OnceLock<tpcn::Model<'static>>, blob: &'static [u8]) -> &'static tpcn::Model<'static> {
    cell.get_or_init(|| match tpcn::Model::from_bytes(blob) {
        Ok(m) => m,
        Err(e) => panic!("a fuzz model does not load: {e}"),
    })
}

/// The 8-bit conversion of the same weights, `models/default-a8.tpcn`, embedded: the `ffi` target's model, which
/// every C engine kind runs (`TPCN_ENGINE_INT8_SMALL` stores 8-bit activations and refuses the 12-bit default).
pub fn model_a8_blob() -> &'static [u8] {
    include_bytes!("../../models/default-a8.tpcn")
}

/// The validated model of [`model_a8_blob`].
pub fn model_a8() -> &'static tpcn::Model<'static> {
    static MODEL: OnceLock<tpcn::Model<'static>> = OnceLock::new();
    loaded(&MODEL, model_a8_blob())
}

/// Reads values from a fuzz input; past its end every read gives 0.
pub struct Reader<'a> {
    data: &'a [u8],
}

impl<'a> Reader<'a> {
    /// A reader over `data`.
    pub fn new(data: &'a [u8]) -> Reader<'a> {
        Reader { data }
    }
    /// True when every byte was read.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
    /// The unread bytes.
    pub fn rest(&self) -> &'a [u8] {
        self.data
    }
    /// Up to `n` bytes.
    pub fn take(&mut self, n: usize) -> &'a [u8] {
        let (a, b) = self.data.split_at(n.min(self.data.len()));
        self.data = b;
        a
    }
    /// `N` bytes, zero padded.
    pub fn array<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        let src = self.take(N);
        out[..src.len()].copy_from_slice(src);
        out
    }
    /// One byte.
    pub fn u8(&mut self) -> u8 {
        self.array::<1>()[0]
    }
    /// A little-endian u16.
    pub fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.array())
    }
    /// A little-endian u32.
    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.array())
    }
    /// A little-endian i64.
    pub fn i64(&mut self) -> i64 {
        i64::from_le_bytes(self.array())
    }
    /// A little-endian f64 (any bits: NaN, infinities, subnormals).
    pub fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.array())
    }

    /// A coordinate: mostly on a coarse grid near the origin (so that points meet in balls and voxels and survive
    /// the crop), sometimes any f64 bit pattern, sometimes a chosen extreme.
    pub fn coord(&mut self) -> f64 {
        let tag = self.u8();
        match tag >> 5 {
            0..=4 => f64::from(self.u8() as i8) * [0.05, 0.4, 1.7, 0.013][(tag & 3) as usize],
            5 => self.f64(),
            _ => [
                0.0,
                -0.0,
                48.0,
                -48.0,
                48.000001,
                1e300,
                -1e300,
                f64::MAX,
                f64::MIN,
                f64::MIN_POSITIVE,
                5e-324,
                f64::NAN,
                f64::INFINITY,
                f64::NEG_INFINITY,
                1e9,
                0.2,
            ][(tag & 15) as usize],
        }
    }

    /// A frame: mostly 0..=19, sometimes any i8 or a full i32.
    pub fn frame(&mut self) -> i32 {
        let b = self.u8();
        match b >> 6 {
            0 | 1 => i32::from(b % 20),
            2 => i32::from(b as i8),
            _ => self.u32() as i32,
        }
    }
}

/// One decoded instance.
#[derive(Clone, Debug)]
pub struct RawInstance {
    /// Kind.
    pub kind: Kind,
    /// Track id.
    pub track: i64,
    /// Points as given (any values).
    pub points: Vec<Point>,
}

/// Decodes instances until the input ends: per instance a kind byte, a track id, a point count and the points. A
/// flag bit makes the frames of an agent increase so that most scenes validate; without it they are arbitrary.
pub fn instances(r: &mut Reader<'_>, max_points: usize) -> Vec<RawInstance> {
    let mut out: Vec<RawInstance> = Vec::new();
    while !r.is_empty() {
        let head = r.u8();
        let kind = match head % 3 {
            0 => Kind::Target,
            1 => Kind::Agent,
            _ => Kind::Lane,
        };
        // a small id: mostly new (unique in the scene), one in 16 the previous instance's (a duplicate)
        let track = if head & 0x80 != 0 {
            r.i64()
        } else {
            match (r.u8() % 16, out.last()) {
                (15, Some(prev)) => prev.track,
                (b, _) => out.len() as i64 * 16 + i64::from(b),
            }
        };
        let n = (r.u8() as usize) % (max_points + 1);
        let ordered = head & 0x40 != 0;
        let mut frame = i32::from(r.u8() % 20);
        let mut points = Vec::with_capacity(n);
        for _ in 0..n {
            let (x, y) = (r.coord(), r.coord());
            let f = match (kind, ordered) {
                (Kind::Lane, true) => 0,
                (_, true) => {
                    let f = frame;
                    frame += 1 + i32::from(r.u8() % 3);
                    f
                }
                _ => r.frame(),
            };
            points.push(Point::new(x, y, f));
        }
        // an ordered target ends at t = 19
        if kind == Kind::Target && ordered {
            if let Some(last) = points.last_mut() {
                last.frame = 19;
            }
            let n = points.len();
            for (k, p) in points.iter_mut().enumerate() {
                p.frame = 19 - (n - 1 - k).min(19) as i32;
            }
        }
        out.push(RawInstance { kind, track, points });
    }
    out
}

/// Every bit of a prediction's outputs, for bit-exact comparisons (determinism, capacity independence).
pub fn fingerprint(p: &tpcn::Prediction<'_>) -> Vec<u64> {
    let mut v = vec![p.agents.len() as u64, p.counters.points_used as u64, p.counters.points_cropped as u64];
    v.extend(p.counters.voxels.iter().chain(&p.counters.neighbours).map(|&c| c as u64));
    v.extend([p.frame.origin[0].to_bits(), p.frame.origin[1].to_bits(), p.frame.c.to_bits(), p.frame.s.to_bits()]);
    for a in p.agents {
        v.extend([a.track as u64, u64::from(a.instance), u64::from(a.index), a.modes as u64]);
        v.extend(a.anchor.iter().map(|x| u64::from(x.to_bits())));
        v.extend(a.disp().iter().map(|x| u64::from(x.to_bits())));
        v.extend(a.order.iter().map(|&o| u64::from(o)));
        v.extend(a.world().iter().flatten().flatten().map(|x| x.to_bits()));
        v.extend(a.local().iter().flatten().flatten().map(|x| u64::from(x.to_bits())));
    }
    v
}

/// Checks what every successful forecast must satisfy (docs/MODEL.md 3.4, docs/RELIABILITY.md): the target first
/// and from the scene's target instance, each agent an agent of the scene with its track id, `modes` modes, `disp`
/// ascending, every number finite (for coordinates within 1e9 m of the target's origin, docs/RELIABILITY.md), the
/// counters consistent with the scene. Panics (a fuzz finding) otherwise.
pub fn check_prediction<const SP: usize, const SI: usize>(
    scene: &tpcn::Scene<SP, SI>,
    model: &tpcn::Model<'_>,
    p: &tpcn::Prediction<'_>,
) {
    let inst = scene.instances();
    let c = &p.counters;
    assert_eq!(c.points_used + c.points_cropped, scene.point_count(), "every point is used or cropped");
    assert_eq!(c.agents, p.agents.len());
    let scene_agents = inst.iter().filter(|i| i.kind != Kind::Lane).count();
    assert_eq!(c.agents + c.agents_not_forecast, scene_agents, "every agent is forecast or counted as not");
    assert!(c.instances <= inst.len() && c.points_used >= 1);
    let first = p.agents.first().expect("a forecast has the target");
    let target = inst.iter().position(|i| i.kind == Kind::Target).expect("a scene that predicts has a target");
    assert_eq!(first.instance as usize, target, "the target is forecast first");
    assert!(p.frame.origin.iter().chain([&p.frame.c, &p.frame.s]).all(|v| v.is_finite()), "frame {:?}", p.frame);
    assert!(((p.frame.c * p.frame.c + p.frame.s * p.frame.s) - 1.0).abs() < 1e-9, "rotation {:?}", p.frame);
    // the documented range of finite outputs: every coordinate within 1e9 m of the target's origin
    let o = p.frame.origin;
    let sane =
        inst.iter().all(|i| scene.xy(i).iter().all(|q| (q[0] - o[0]).abs() <= 1e9 && (q[1] - o[1]).abs() <= 1e9));
    let mut prev_instance = None;
    for (k, a) in p.agents.iter().enumerate() {
        let src = inst.get(a.instance as usize).expect("an agent is an instance of the scene");
        assert!(src.kind != Kind::Lane, "lanes are not forecast");
        assert_eq!(src.track, a.track);
        if k > 0 {
            assert_eq!(src.kind, Kind::Agent);
            assert!(prev_instance < Some(a.instance), "agents in canonical order");
            prev_instance = Some(a.instance);
        }
        assert_eq!(a.modes, model.config().modes);
        assert!(a.disp().windows(2).all(|w| w[0] <= w[1]), "disp ascending: {:?}", a.disp());
        assert!(a.disp().iter().all(|d| d.is_finite()), "disp {:?}", a.disp());
        assert!(a.anchor.iter().all(|v| v.is_finite() && v.abs() <= model.config().crop), "anchor {:?}", a.anchor);
        if sane {
            assert!(a.world().iter().flatten().flatten().all(|v| v.is_finite()), "world of agent {k}");
            assert!(a.local().iter().flatten().flatten().all(|v| v.is_finite()), "local of agent {k}");
        }
    }
}
