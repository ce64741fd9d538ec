//! ROS message definitions as an MCAP `ros2msg` schema or a ROS 1 bag's connection header
//! carries them: the message's own fields, then each type it uses after a line of `=` and
//! `MSG: pkg/Type` (ROS 1's `time` and `duration` read as `builtin_interfaces`' `Time` and
//! `Duration`, fields `sec` and `nanosec`). Constants and
//! default values are read past; bounded strings and arrays (`string<=N`, `T[<=N]`) decode as
//! unbounded ones. [`Value`] is a decoded message.

use crate::RosError;
use std::collections::BTreeMap;

/// A field's element type.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FieldType {
    /// `bool`.
    Bool,
    /// `int8`…`int64` (bytes).
    Int(usize),
    /// `uint8`…`uint64`, `byte`, `char` (bytes).
    Uint(usize),
    /// `float32`, `float64` (bytes).
    Float(usize),
    /// `string` (and `wstring`, read as bytes).
    String,
    /// Another message, `pkg/Type`.
    Message(String),
}

/// How many of a field there are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Count {
    /// One.
    One,
    /// A fixed array of N.
    Fixed(usize),
    /// A sequence (length first).
    Sequence,
}

/// One field of a definition.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Field {
    /// Its name.
    pub name: String,
    /// Its element type.
    pub ty: FieldType,
    /// How many.
    pub count: Count,
}

/// Every definition a schema holds, by full name `pkg/Type`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Definitions {
    /// The message's own type.
    pub root: String,
    /// Fields per type.
    pub types: BTreeMap<String, Vec<Field>>,
}

/// `pkg/msg/Type` → `pkg/Type`.
pub fn normalise(name: &str) -> String {
    let parts: Vec<&str> = name.split('/').collect();
    match parts.as_slice() {
        [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        _ => name.to_string(),
    }
}

fn primitive(t: &str) -> Option<FieldType> {
    Some(match t {
        "bool" => FieldType::Bool,
        "int8" => FieldType::Int(1),
        "int16" => FieldType::Int(2),
        "int32" => FieldType::Int(4),
        "int64" => FieldType::Int(8),
        "uint8" | "byte" | "char" => FieldType::Uint(1),
        "uint16" => FieldType::Uint(2),
        "uint32" => FieldType::Uint(4),
        "uint64" => FieldType::Uint(8),
        "float32" => FieldType::Float(4),
        "float64" => FieldType::Float(8),
        t if t == "string" || t == "wstring" || t.starts_with("string<=") => FieldType::String,
        _ => return None,
    })
}

/// One field line (`type name [default]`), in package `pkg`; `None` for a constant.
fn field(line: &str, pkg: &str) -> Result<Option<Field>, RosError> {
    let mut words = line.split_whitespace();
    let (Some(ty), Some(name)) = (words.next(), words.next()) else {
        return Err(RosError::Message(format!(
            "message definition: {line:?} is not `type name`"
        )));
    };
    if name.contains('=') || words.clone().next().is_some_and(|w| w.starts_with('=')) {
        return Ok(None);
    }
    let (base, count) = match ty.find('[') {
        Some(i) => {
            let inside = ty[i + 1..].trim_end_matches(']');
            let count = match inside {
                "" => Count::Sequence,
                s if s.starts_with("<=") => Count::Sequence,
                s => Count::Fixed(s.parse().map_err(|_| {
                    RosError::Message(format!("message definition: bad array size in {ty:?}"))
                })?),
            };
            (&ty[..i], count)
        }
        None => (ty, Count::One),
    };
    let ty = match primitive(base) {
        Some(p) => p,
        // ROS 1's built-in time types, read as ROS 2's (same layout: 4 + 4 bytes).
        None if base == "time" => FieldType::Message("builtin_interfaces/Time".into()),
        None if base == "duration" => FieldType::Message("builtin_interfaces/Duration".into()),
        None if base == "Header" => FieldType::Message("std_msgs/Header".into()),
        None if base.contains('/') => FieldType::Message(normalise(base)),
        None => FieldType::Message(format!("{pkg}/{base}")),
    };
    Ok(Some(Field {
        name: name.to_string(),
        ty,
        count,
    }))
}

impl Definitions {
    /// Parses the schema of type `name` (`pkg/msg/Type`) from its `ros2msg` text.
    pub fn parse(name: &str, text: &str) -> Result<Definitions, RosError> {
        let root = normalise(name);
        let mut types: BTreeMap<String, Vec<Field>> = BTreeMap::new();
        let mut current = root.clone();
        let mut fields = Vec::new();
        for raw in text.lines() {
            let line = raw.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            if line.chars().all(|c| c == '=') {
                types.insert(current.clone(), std::mem::take(&mut fields));
                continue;
            }
            if let Some(t) = line.strip_prefix("MSG:") {
                current = normalise(t.trim());
                continue;
            }
            let pkg = current.split('/').next().unwrap_or("");
            if let Some(f) = field(line, pkg)? {
                fields.push(f);
            }
        }
        types.insert(current, fields);
        let defs = Definitions { root, types };
        defs.check()?;
        Ok(defs)
    }

    /// Every message type used is defined (builtin `Time`/`Duration` included).
    fn check(&self) -> Result<(), RosError> {
        for (ty, fields) in &self.types {
            for f in fields {
                if let FieldType::Message(m) = &f.ty {
                    if !self.types.contains_key(m) && builtin(m).is_none() {
                        return Err(RosError::Message(format!(
                            "message definition of {}: {ty}.{} has type {m}, which the schema \
                             does not define",
                            self.root, f.name
                        )));
                    }
                }
            }
        }
        Ok(())
    }

    /// The fields of `ty` (builtins included).
    pub fn fields(&self, ty: &str) -> Option<Vec<Field>> {
        self.types.get(ty).cloned().or_else(|| builtin(ty))
    }
}

/// `builtin_interfaces/Time` and `Duration`: `int32 sec, uint32 nanosec`.
fn builtin(ty: &str) -> Option<Vec<Field>> {
    matches!(
        ty,
        "builtin_interfaces/Time" | "builtin_interfaces/Duration"
    )
    .then(|| {
        vec![
            Field {
                name: "sec".into(),
                ty: FieldType::Int(4),
                count: Count::One,
            },
            Field {
                name: "nanosec".into(),
                ty: FieldType::Uint(4),
                count: Count::One,
            },
        ]
    })
}

/// A decoded message or field.
#[derive(Clone, Debug, PartialEq)]
pub enum Value {
    /// A boolean.
    Bool(bool),
    /// A signed integer.
    Int(i64),
    /// An unsigned integer.
    Uint(u64),
    /// A floating-point number.
    Float(f64),
    /// A string.
    String(String),
    /// An array or sequence.
    Array(Vec<Value>),
    /// An array or sequence of `uint8`/`byte`/`char` (image data, blobs), kept as bytes.
    Bytes(Vec<u8>),
    /// A message: its fields in order.
    Message(Vec<(String, Value)>),
}

impl Value {
    /// The field at a dotted path, e.g. `pose.position.x`; an array's element by its index
    /// (`q.3`).
    pub fn get(&self, path: &str) -> Option<&Value> {
        path.split('.').try_fold(self, |v, name| match v {
            Value::Message(fields) => fields.iter().find(|(n, _)| n == name).map(|(_, v)| v),
            Value::Array(items) => name.parse::<usize>().ok().and_then(|i| items.get(i)),
            _ => None,
        })
    }

    /// A number as f64.
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Value::Float(x) => Some(x),
            Value::Int(x) => Some(x as f64),
            Value::Uint(x) => Some(x as f64),
            _ => None,
        }
    }

    /// The number at `path`.
    pub fn f64_at(&self, path: &str) -> Option<f64> {
        self.get(path).and_then(Value::as_f64)
    }

    /// The bytes at `path` (a `uint8[]` field).
    pub fn bytes_at(&self, path: &str) -> Option<&[u8]> {
        match self.get(path)? {
            Value::Bytes(b) => Some(b),
            _ => None,
        }
    }

    /// The string at `path`.
    pub fn str_at(&self, path: &str) -> Option<&str> {
        match self.get(path)? {
            Value::String(s) => Some(s),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_schema_with_dependencies_parses() {
        let d = Definitions::parse("geometry_msgs/msg/PoseStamped", crate::viewer::POSE_STAMPED)
            .unwrap();
        assert_eq!(d.root, "geometry_msgs/PoseStamped");
        let f = d.fields("geometry_msgs/PoseStamped").unwrap();
        assert_eq!(f[0].ty, FieldType::Message("std_msgs/Header".into()));
        assert_eq!(f[1].ty, FieldType::Message("geometry_msgs/Pose".into()));
        let h = d.fields("std_msgs/Header").unwrap();
        assert_eq!(h[1].ty, FieldType::String);
    }

    #[test]
    fn constants_defaults_arrays_and_missing_types() {
        let d = Definitions::parse(
            "vendor/msg/Cart",
            "uint8 MODE_A=1\nfloat64[3] xyz_mm\nfloat32 gain 0.5\nint32[] ids\nstring<=8 tag\n",
        )
        .unwrap();
        let f = d.fields("vendor/Cart").unwrap();
        assert_eq!(f.len(), 4);
        assert_eq!(f[0].count, Count::Fixed(3));
        assert_eq!(f[2].count, Count::Sequence);
        let err = Definitions::parse("a/msg/B", "Missing thing\n").unwrap_err();
        assert!(err.to_string().contains("a/Missing"), "{err}");
    }
}
