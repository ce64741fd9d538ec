//! The CDR encoding of ROS 2 messages (XCDR1, as `rmw` writes it): a 4-byte encapsulation
//! header (`00 01` little-endian, `00 00` big-endian), then each primitive aligned to its own
//! size (at most 8) from the end of the header; strings as a `u32` length counting a final
//! NUL, then the bytes and the NUL; sequences as a `u32` count, then the elements; fixed
//! arrays as the elements alone. [`decode`] reads any message from its [`Definitions`];
//! [`Encoder`] writes them (little-endian).

use crate::msg::{Count, Definitions, Field, FieldType, Value};
use crate::RosError;

/// Most elements one sequence may claim (a corrupt length must not allocate gigabytes).
const MAX_SEQUENCE: usize = 1 << 26;

struct Decoder<'a> {
    data: &'a [u8],
    at: usize,
    little: bool,
    /// CDR aligns each primitive from the end of its 4-byte header; ROS 1 packs them.
    aligned: bool,
    /// Where the aligned data starts.
    origin: usize,
}

fn short(what: &str) -> RosError {
    RosError::Message(format!("CDR message cut short reading {what}"))
}

impl Decoder<'_> {
    fn align(&mut self, n: usize) {
        if self.aligned {
            let rel = self.at - self.origin;
            self.at += (n - rel % n) % n;
        }
    }

    fn bytes(&mut self, n: usize, what: &str) -> Result<&[u8], RosError> {
        let s = self
            .data
            .get(self.at..self.at.checked_add(n).ok_or_else(|| short(what))?)
            .ok_or_else(|| short(what))?;
        self.at += n;
        Ok(s)
    }

    fn uint(&mut self, n: usize, what: &str) -> Result<u64, RosError> {
        self.align(n);
        let little = self.little;
        let b = self.bytes(n, what)?;
        let mut v = 0u64;
        for k in 0..n {
            let byte = if little { b[n - 1 - k] } else { b[k] };
            v = (v << 8) | byte as u64;
        }
        Ok(v)
    }

    fn value(&mut self, defs: &Definitions, ty: &FieldType, name: &str) -> Result<Value, RosError> {
        Ok(match ty {
            FieldType::Bool => Value::Bool(self.uint(1, name)? != 0),
            FieldType::Uint(n) => Value::Uint(self.uint(*n, name)?),
            FieldType::Int(n) => {
                let raw = self.uint(*n, name)?;
                let shift = 64 - 8 * *n as u32;
                Value::Int(((raw << shift) as i64) >> shift)
            }
            FieldType::Float(4) => Value::Float(f32::from_bits(self.uint(4, name)? as u32) as f64),
            FieldType::Float(_) => Value::Float(f64::from_bits(self.uint(8, name)?)),
            FieldType::String => {
                let n = self.uint(4, name)? as usize;
                let b = self.bytes(n, name)?;
                let b = b.strip_suffix(&[0]).unwrap_or(b);
                Value::String(String::from_utf8_lossy(b).into_owned())
            }
            FieldType::Message(m) => {
                let fields = defs.fields(m).ok_or_else(|| {
                    RosError::Message(format!("CDR: type {m} of {name} is not defined"))
                })?;
                self.message(defs, &fields)?
            }
        })
    }

    fn message(&mut self, defs: &Definitions, fields: &[Field]) -> Result<Value, RosError> {
        let mut out = Vec::with_capacity(fields.len());
        for f in fields {
            let v = match f.count {
                Count::One => self.value(defs, &f.ty, &f.name)?,
                Count::Fixed(n) if f.ty == FieldType::Uint(1) => {
                    Value::Bytes(self.bytes(n, &f.name)?.to_vec())
                }
                Count::Fixed(n) => Value::Array(
                    (0..n)
                        .map(|_| self.value(defs, &f.ty, &f.name))
                        .collect::<Result<_, _>>()?,
                ),
                Count::Sequence => {
                    let n = self.uint(4, &f.name)? as usize;
                    if n > MAX_SEQUENCE || n > self.data.len() {
                        return Err(RosError::Message(format!(
                            "CDR: sequence {} claims {n} elements in a {}-byte message",
                            f.name,
                            self.data.len()
                        )));
                    }
                    match f.ty {
                        FieldType::Uint(1) => Value::Bytes(self.bytes(n, &f.name)?.to_vec()),
                        _ => Value::Array(
                            (0..n)
                                .map(|_| self.value(defs, &f.ty, &f.name))
                                .collect::<Result<_, _>>()?,
                        ),
                    }
                }
            };
            out.push((f.name.clone(), v));
        }
        Ok(Value::Message(out))
    }
}

/// Decodes one CDR message of the root type of `defs`.
pub fn decode(defs: &Definitions, data: &[u8]) -> Result<Value, RosError> {
    let little = match data.get(..2) {
        Some([0, 1]) | Some([0, 3]) => true,
        Some([0, 0]) | Some([0, 2]) => false,
        _ => {
            return Err(RosError::Message(
                "CDR: no XCDR1 encapsulation header (00 00 / 00 01)".into(),
            ))
        }
    };
    if data.len() < 4 {
        return Err(short("the encapsulation header"));
    }
    let fields = defs
        .fields(&defs.root)
        .ok_or_else(|| RosError::Message(format!("CDR: {} is not defined", defs.root)))?;
    Decoder {
        data,
        at: 4,
        little,
        aligned: true,
        origin: 4,
    }
    .message(defs, &fields)
}

/// Decodes one ROS 1 message (packed little-endian, strings as length and bytes) of the root
/// type of `defs`.
pub fn decode_ros1(defs: &Definitions, data: &[u8]) -> Result<Value, RosError> {
    let fields = defs
        .fields(&defs.root)
        .ok_or_else(|| RosError::Message(format!("ROS 1: {} is not defined", defs.root)))?;
    Decoder {
        data,
        at: 0,
        little: true,
        aligned: false,
        origin: 0,
    }
    .message(defs, &fields)
}

/// Writes a CDR message (little-endian), field by field in definition order.
#[derive(Clone, Debug)]
pub struct Encoder {
    buf: Vec<u8>,
}

impl Default for Encoder {
    fn default() -> Self {
        Encoder::new()
    }
}

impl Encoder {
    /// An empty message (the encapsulation header written).
    pub fn new() -> Encoder {
        Encoder {
            buf: vec![0, 1, 0, 0],
        }
    }

    fn align(&mut self, n: usize) {
        let rel = self.buf.len() - 4;
        let pad = (n - rel % n) % n;
        self.buf.extend(std::iter::repeat_n(0, pad));
    }

    /// A `bool`.
    pub fn bool(&mut self, v: bool) -> &mut Self {
        self.buf.push(v as u8);
        self
    }

    /// An `int32`.
    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.align(4);
        self.buf.extend(v.to_le_bytes());
        self
    }

    /// A `uint32`.
    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        self.buf.extend(v.to_le_bytes());
        self
    }

    /// A `float64`.
    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        self.buf.extend(v.to_le_bytes());
        self
    }

    /// A `string`.
    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.buf.extend(s.as_bytes());
        self.buf.push(0);
        self
    }

    /// A `uint8[]` (or `byte[]`).
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        self.u32(b.len() as u32);
        self.buf.extend(b);
        self
    }

    /// A `std_msgs/Header` at `time` (s) in `frame`.
    pub fn header(&mut self, time: f64, frame: &str) -> &mut Self {
        let (sec, nanosec) = split_time(time);
        self.i32(sec).u32(nanosec).string(frame)
    }

    /// A `geometry_msgs/Pose` of planar pose `(x, y, θ)` at z = 0.
    pub fn planar_pose(&mut self, x: f64, y: f64, theta: f64) -> &mut Self {
        let (s, c) = (0.5 * theta).sin_cos();
        self.f64(x).f64(y).f64(0.0).f64(0.0).f64(0.0).f64(s).f64(c)
    }

    /// The message.
    pub fn finish(&self) -> Vec<u8> {
        self.buf.clone()
    }
}

/// Seconds → nanoseconds since the epoch (an MCAP log time), through [`split_time`] so the
/// nanoseconds are exact where `t · 1e9` in f64 would round them; negative times clamp to 0.
pub fn nanos(t: f64) -> u64 {
    let (sec, nanosec) = split_time(t);
    (sec.max(0) as u64) * 1_000_000_000 + nanosec as u64
}

/// Seconds → `(sec, nanosec)` of a `builtin_interfaces/Time`, rounded to the nanosecond.
pub fn split_time(time: f64) -> (i32, u32) {
    let sec = time.floor();
    let mut nanosec = ((time - sec) * 1e9).round();
    let mut sec = sec as i64;
    if nanosec >= 1e9 {
        nanosec -= 1e9;
        sec += 1;
    }
    (
        sec.clamp(i32::MIN as i64, i32::MAX as i64) as i32,
        nanosec as u32,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_encoded_pose_stamped_decodes_from_its_schema() {
        let defs = Definitions::parse("geometry_msgs/msg/PoseStamped", crate::viewer::POSE_STAMPED)
            .unwrap();
        let mut e = Encoder::new();
        e.header(1466000000.25, "world").planar_pose(0.1, -0.2, 0.3);
        let v = decode(&defs, &e.finish()).unwrap();
        assert_eq!(v.f64_at("header.stamp.sec"), Some(1466000000.0));
        assert_eq!(v.f64_at("header.stamp.nanosec"), Some(250_000_000.0));
        assert_eq!(
            v.get("header.frame_id"),
            Some(&Value::String("world".into()))
        );
        assert_eq!(v.f64_at("pose.position.y"), Some(-0.2));
        let w = v.f64_at("pose.orientation.w").unwrap();
        assert!((w - 0.15f64.cos()).abs() < 1e-15);
        // Cut short: a clear error, no panic.
        let bytes = e.finish();
        assert!(decode(&defs, &bytes[..bytes.len() - 3]).is_err());
        assert!(decode(&defs, &[1, 2]).is_err());
    }

    #[test]
    fn alignment_signed_fixed_arrays_and_sequences() {
        let defs = Definitions::parse(
            "v/msg/M",
            "uint8 a\nint16 b\nfloat64[2] c\nint32[] d\nstring s\nbool t\n",
        )
        .unwrap();
        let mut buf = vec![0u8, 1, 0, 0];
        buf.push(7); // a
        buf.push(0); // pad to 2
        buf.extend((-3i16).to_le_bytes()); // b
        buf.extend([0u8; 4]); // pad to 8
        buf.extend(1.5f64.to_le_bytes());
        buf.extend((-2.5f64).to_le_bytes());
        buf.extend(2u32.to_le_bytes());
        buf.extend((-1i32).to_le_bytes());
        buf.extend(9i32.to_le_bytes());
        buf.extend(3u32.to_le_bytes());
        buf.extend(b"hi\0");
        buf.push(1);
        let v = decode(&defs, &buf).unwrap();
        assert_eq!(v.get("a"), Some(&Value::Uint(7)));
        assert_eq!(v.get("b"), Some(&Value::Int(-3)));
        assert_eq!(
            v.get("c"),
            Some(&Value::Array(vec![Value::Float(1.5), Value::Float(-2.5)]))
        );
        assert_eq!(
            v.get("d"),
            Some(&Value::Array(vec![Value::Int(-1), Value::Int(9)]))
        );
        assert_eq!(v.get("s"), Some(&Value::String("hi".into())));
        assert_eq!(v.get("t"), Some(&Value::Bool(true)));
        // A sequence claiming more elements than the message has bytes.
        let mut bad = buf.clone();
        bad[28..32].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode(&defs, &bad)
            .unwrap_err()
            .to_string()
            .contains("claims"));
    }

    #[test]
    fn times_split_to_the_nanosecond() {
        assert_eq!(split_time(1.5), (1, 500_000_000));
        assert_eq!(split_time(1.999_999_999_9), (2, 0));
        assert_eq!(split_time(-0.25), (-1, 750_000_000));
    }
}
