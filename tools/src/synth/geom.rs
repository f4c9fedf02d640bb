//! Plane geometry for the generator: 2-vectors and arc-length parameterised polylines.
//!
//! Only `+ - * /`, `sqrt` (correctly rounded everywhere) and the `libm` crate's `sin`/`cos`/`atan2` are used, so
//! every result is the same on every platform.

/// A point or vector in the plane, metres.
pub type V2 = [f64; 2];

/// `a + b`.
pub fn add(a: V2, b: V2) -> V2 {
    [a[0] + b[0], a[1] + b[1]]
}

/// `a - b`.
pub fn sub(a: V2, b: V2) -> V2 {
    [a[0] - b[0], a[1] - b[1]]
}

/// `k * a`.
pub fn scale(a: V2, k: f64) -> V2 {
    [a[0] * k, a[1] * k]
}

/// Dot product.
pub fn dot(a: V2, b: V2) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// Euclidean length.
pub fn norm(a: V2) -> f64 {
    dot(a, a).sqrt()
}

/// Unit vector along `a`, `(1, 0)` for a zero vector.
pub fn unit(a: V2) -> V2 {
    let n = norm(a);
    if n > 0.0 {
        scale(a, 1.0 / n)
    } else {
        [1.0, 0.0]
    }
}

/// Unit vector at angle `phi` (radians, counter-clockwise from +x).
pub fn dir(phi: f64) -> V2 {
    [libm::cos(phi), libm::sin(phi)]
}

/// Right-hand normal of a direction (`(y, -x)`): traffic keeps right, lanes lie at negative offsets.
pub fn right(d: V2) -> V2 {
    [d[1], -d[0]]
}

/// `a + (b - a) * t`.
pub fn lerp(a: V2, b: V2, t: f64) -> V2 {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]
}

/// Heading angle of a direction, radians in `(-pi, pi]`.
pub fn heading(d: V2) -> f64 {
    libm::atan2(d[1], d[0])
}

/// A polyline with cumulative arc length: `s[0] = 0`, `s[k]` = length up to point `k`.
#[derive(Clone, Debug)]
pub struct Polyline {
    /// The vertices (at least one).
    pub pts: Vec<V2>,
    /// Cumulative arc length at each vertex.
    pub s: Vec<f64>,
}

impl Polyline {
    /// Build from vertices (an empty list becomes the single point at the origin).
    pub fn new(mut pts: Vec<V2>) -> Polyline {
        if pts.is_empty() {
            pts.push([0.0, 0.0]);
        }
        let mut s = Vec::with_capacity(pts.len());
        let mut acc = 0.0;
        s.push(0.0);
        for w in pts.windows(2) {
            acc += norm(sub(w[1], w[0]));
            s.push(acc);
        }
        Polyline { pts, s }
    }

    /// Total length.
    pub fn length(&self) -> f64 {
        self.s[self.s.len() - 1]
    }

    /// Index `i` of the segment `[i, i + 1]` holding arc length `s` (clamped to the first / last segment).
    fn segment(&self, s: f64) -> usize {
        let n = self.pts.len();
        if n < 2 {
            return 0;
        }
        let k = self.s.partition_point(|&x| x <= s);
        k.saturating_sub(1).min(n - 2)
    }

    /// Position and unit tangent at arc length `s`; beyond either end the end segment is extended linearly.
    pub fn eval(&self, s: f64) -> (V2, V2) {
        if self.pts.len() < 2 {
            return (self.pts[0], [1.0, 0.0]);
        }
        let i = self.segment(s);
        let (a, b) = (self.pts[i], self.pts[i + 1]);
        let len = self.s[i + 1] - self.s[i];
        let t = if len > 0.0 { (s - self.s[i]) / len } else { 0.0 };
        (lerp(a, b, t), unit(sub(b, a)))
    }

    /// Points from arc length `a` to `b` at (about) `step` spacing: `max(1, round((b - a) / step))` equal
    /// intervals, both ends included.
    pub fn resample(&self, a: f64, b: f64, step: f64) -> Vec<V2> {
        let n = (((b - a) / step).round() as usize).max(1);
        (0..=n).map(|k| self.eval(a + (b - a) * k as f64 / n as f64).0).collect()
    }
}

/// Distance from `p` to the segment `[a, b]`.
pub fn dist_to_segment(p: V2, a: V2, b: V2) -> f64 {
    let ab = sub(b, a);
    let l2 = dot(ab, ab);
    let t = if l2 > 0.0 { (dot(sub(p, a), ab) / l2).clamp(0.0, 1.0) } else { 0.0 };
    norm(sub(p, lerp(a, b, t)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eval_interpolates_and_extends() {
        let p = Polyline::new(vec![[0.0, 0.0], [3.0, 4.0], [3.0, 10.0]]);
        assert_eq!(p.length(), 11.0);
        assert_eq!(p.eval(2.5).0, [1.5, 2.0]);
        assert_eq!(p.eval(8.0), ([3.0, 7.0], [0.0, 1.0]));
        assert_eq!(p.eval(12.0).0, [3.0, 11.0]);
        assert_eq!(p.eval(-5.0).0, [-3.0, -4.0]);
    }

    #[test]
    fn resample_spacing() {
        let p = Polyline::new(vec![[0.0, 0.0], [10.4, 0.0]]);
        let r = p.resample(0.0, 10.4, 1.0);
        assert_eq!(r.len(), 11);
        assert!((r[1][0] - 1.04).abs() < 1e-12);
        assert_eq!(r[10], [10.4, 0.0]);
    }

    #[test]
    fn segment_distance() {
        assert_eq!(dist_to_segment([1.0, 2.0], [0.0, 0.0], [4.0, 0.0]), 2.0);
        assert_eq!(dist_to_segment([7.0, 4.0], [0.0, 0.0], [4.0, 0.0]), 5.0);
    }
}
