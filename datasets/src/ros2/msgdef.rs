//! ROS 2 `.msg` definitions as rosbag2 embeds them in a schema (`ros2msg` encoding): the
//! top-level definition first, then each dependency after a line of 80 `=` and a line
//! `MSG: pkg/msg/Type` (or `MSG: pkg/Type`).
//!
//! ```text
//! # comment                       ignored (also after a field)
//! float64 x                       a field
//! float64 y 0.5                   a field with a default value (ignored)
//! int32 FOO=3                     a constant (ignored)
//! float64[9] k                    fixed-size array
//! float64[] d                     unbounded sequence
//! int32[<=3] s                    bounded sequence (the same on the wire)
//! string<=10 name                 bounded string
//! Header header                   std_msgs/Header
//! Point2D center                  a type of the same package
//! geometry_msgs/Point position    a type of another package
//! ```
//!
//! Types are keyed `pkg/Type` (without `msg/`). The parser is input from strangers: every
//! reference must resolve, cycles and nesting deeper than [`MAX_DEPTH`] are refused, and sizes
//! are bounded.

use std::collections::BTreeMap;

/// The deepest nesting of message types accepted (ROS types nest a handful of levels).
pub const MAX_DEPTH: usize = 32;
/// The largest fixed array length accepted in a definition.
pub const MAX_FIXED_ARRAY: usize = 1 << 20;

/// A primitive type.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[allow(missing_docs)]
pub enum Primitive {
    Bool,
    Byte,
    Char,
    Int8,
    UInt8,
    Int16,
    UInt16,
    Int32,
    UInt32,
    Int64,
    UInt64,
    Float32,
    Float64,
}

impl Primitive {
    /// Its size on the wire (bytes), which is also its CDR alignment.
    #[must_use]
    pub fn size(self) -> usize {
        match self {
            Self::Bool | Self::Byte | Self::Char | Self::Int8 | Self::UInt8 => 1,
            Self::Int16 | Self::UInt16 => 2,
            Self::Int32 | Self::UInt32 | Self::Float32 => 4,
            Self::Int64 | Self::UInt64 | Self::Float64 => 8,
        }
    }

    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "bool" => Self::Bool,
            "byte" => Self::Byte,
            "char" => Self::Char,
            "int8" => Self::Int8,
            "uint8" => Self::UInt8,
            "int16" => Self::Int16,
            "uint16" => Self::UInt16,
            "int32" => Self::Int32,
            "uint32" => Self::UInt32,
            "int64" => Self::Int64,
            "uint64" => Self::UInt64,
            "float32" => Self::Float32,
            "float64" => Self::Float64,
            _ => return None,
        })
    }
}

/// What a field holds, before any array.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BaseType {
    /// A primitive.
    Primitive(Primitive),
    /// A UTF-8 string (bounded or not).
    String,
    /// A wide string (its wire form differs between middlewares: not decoded).
    WString,
    /// A message type: its name `pkg/Type` and its index in [`Definitions::types`].
    Message(String, usize),
}

/// How many of the base type a field holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Arity {
    /// One.
    Single,
    /// Exactly `n`, no count on the wire.
    Fixed(usize),
    /// A sequence: a `u32` count, then the elements (bounded or not: the same on the wire).
    Sequence,
}

/// One field of a message.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Field {
    /// Its name.
    pub name: String,
    /// Its base type.
    pub base: BaseType,
    /// One, fixed or a sequence.
    pub arity: Arity,
}

/// One message type's fields, in wire order.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct MessageDef {
    /// Its name, `pkg/Type`.
    pub name: String,
    /// The fields.
    pub fields: Vec<Field>,
    /// The fewest bytes one value of this type takes on the wire (alignment ignored, at least
    /// 1): what a sequence's count is checked against before anything is allocated.
    pub min_size: usize,
    /// `Some(s)` when every value inside is a primitive of `s` bytes (no string, no sequence;
    /// fixed arrays allowed): the type is then `min_size / s` contiguous primitives on the wire,
    /// skipped in one step.
    pub uniform: Option<usize>,
    /// For a uniform type, each field's byte offset from the type's first byte.
    pub offsets: Vec<usize>,
}

impl MessageDef {
    /// The index of the field `name`.
    #[must_use]
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.fields.iter().position(|f| f.name == name)
    }
}

/// A definition that cannot be used.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum MsgDefError {
    /// A line is not a field, a constant or a comment.
    #[error("line {line}: `{text}` is not a field definition")]
    Syntax {
        /// 1-based line in the schema text.
        line: usize,
        /// The line.
        text: String,
    },
    /// A `MSG:` header without a type name.
    #[error("line {line}: a `MSG:` line without a type name")]
    Header {
        /// 1-based line.
        line: usize,
    },
    /// A field refers to a type the text does not define.
    #[error("type {missing} (used by {by}) is not defined in the schema")]
    Undefined {
        /// The missing type.
        missing: String,
        /// The type that refers to it.
        by: String,
    },
    /// Types that contain themselves, or nest deeper than [`MAX_DEPTH`].
    #[error("type {name} nests too deep (a cycle, or more than {MAX_DEPTH} levels)")]
    TooDeep {
        /// The type where the limit was reached.
        name: String,
    },
    /// A fixed array of no elements or more than [`MAX_FIXED_ARRAY`].
    #[error("line {line}: fixed array of {len} elements (1 to {MAX_FIXED_ARRAY})")]
    ArrayTooLarge {
        /// 1-based line.
        line: usize,
        /// Its declared length.
        len: usize,
    },
    /// The same type defined twice.
    #[error("type {name} is defined twice")]
    Duplicate {
        /// The type.
        name: String,
    },
}

/// Every message type of a schema, the top-level one first, with every reference resolved to
/// an index (no lookup by name while decoding).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Definitions {
    /// Every type; the top-level type is `types[0]`.
    pub types: Vec<MessageDef>,
    by_name: BTreeMap<String, usize>,
}

const UNRESOLVED: usize = usize::MAX;

/// `pkg/msg/Type` or `pkg/Type` as `pkg/Type`.
#[must_use]
pub fn normalise(name: &str) -> String {
    let name = name.trim();
    match name.split('/').collect::<Vec<_>>().as_slice() {
        [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        _ => name.to_owned(),
    }
}

fn package_of(name: &str) -> &str {
    name.split('/').next().unwrap_or("")
}

/// The message types one `.msg` body of type `owner` refers to, `pkg/Type`, in field order.
///
/// # Errors
/// A line that does not parse.
pub fn referenced_types(owner: &str, text: &str) -> Result<Vec<String>, MsgDefError> {
    Ok(parse_body(&normalise(owner), text, 1)?
        .fields
        .into_iter()
        .filter_map(|f| match f.base {
            BaseType::Message(name, _) => Some(name),
            _ => None,
        })
        .collect())
}

/// Parses one `.msg` body (no `MSG:` lines) of type `owner`; `first_line` numbers the lines.
fn parse_body(owner: &str, text: &str, first_line: usize) -> Result<MessageDef, MsgDefError> {
    let mut def = MessageDef { name: owner.to_owned(), ..MessageDef::default() };
    for (i, raw) in text.lines().enumerate() {
        let line_no = first_line + i;
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let syntax = || MsgDefError::Syntax { line: line_no, text: raw.trim().to_owned() };
        let mut parts = line.split_whitespace();
        let ty = parts.next().ok_or_else(syntax)?;
        let rest = parts.next().ok_or_else(syntax)?;
        if rest.contains('=') || parts.clone().next().is_some_and(|p| p.starts_with('=')) {
            continue; // a constant: NAME=VALUE
        }
        let name = rest.to_owned();
        if !name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(syntax());
        }
        // Array suffix.
        let (base_text, arity) = match ty.find('[') {
            None => (ty, Arity::Single),
            Some(open) => {
                let inner = ty[open + 1..].strip_suffix(']').ok_or_else(syntax)?;
                let arity = if inner.is_empty() || inner.starts_with("<=") {
                    Arity::Sequence
                } else {
                    let len: usize = inner.parse().map_err(|_| syntax())?;
                    if len == 0 || len > MAX_FIXED_ARRAY {
                        return Err(MsgDefError::ArrayTooLarge { line: line_no, len });
                    }
                    Arity::Fixed(len)
                };
                (&ty[..open], arity)
            }
        };
        let base_name = base_text.split("<=").next().unwrap_or(base_text);
        let base = if let Some(p) = Primitive::parse(base_name) {
            BaseType::Primitive(p)
        } else if base_name == "string" {
            BaseType::String
        } else if base_name == "wstring" {
            BaseType::WString
        } else if base_name == "Header" {
            BaseType::Message("std_msgs/Header".into(), UNRESOLVED)
        } else if base_name.contains('/') {
            BaseType::Message(normalise(base_name), UNRESOLVED)
        } else if base_name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') && !base_name.is_empty() {
            BaseType::Message(format!("{}/{base_name}", package_of(owner)), UNRESOLVED)
        } else {
            return Err(syntax());
        };
        def.fields.push(Field { name, base, arity });
    }
    Ok(def)
}

impl Definitions {
    /// Parses a `ros2msg` schema of type `root` (`pkg/msg/Type`).
    ///
    /// # Errors
    /// A [`MsgDefError`]: a line that does not parse, an undefined type, a cycle, an oversized
    /// array.
    pub fn parse(root: &str, text: &str) -> Result<Self, MsgDefError> {
        let mut defs = Self { types: Vec::new(), by_name: BTreeMap::new() };
        let mut current = normalise(root);
        let mut body = String::new();
        let mut body_start = 1;
        let mut after_separator = false;
        for (i, line) in text.lines().enumerate() {
            let line_no = i + 1;
            let trimmed = line.trim();
            if trimmed.len() >= 3 && trimmed.chars().all(|c| c == '=') {
                defs.insert(&current, &body, body_start)?;
                body.clear();
                after_separator = true;
                continue;
            }
            if after_separator && let Some(name) = trimmed.strip_prefix("MSG:") {
                let name = name.trim();
                if name.is_empty() {
                    return Err(MsgDefError::Header { line: line_no });
                }
                current = normalise(name);
                body_start = line_no + 1;
                after_separator = false;
                continue;
            }
            if body.is_empty() && !after_separator {
                body_start = line_no;
            }
            body.push_str(line);
            body.push('\n');
        }
        defs.insert(&current, &body, body_start)?;
        defs.resolve()?;
        Ok(defs)
    }

    fn insert(&mut self, name: &str, body: &str, first_line: usize) -> Result<(), MsgDefError> {
        let def = parse_body(name, body, first_line)?;
        if self.by_name.insert(name.to_owned(), self.types.len()).is_some() {
            return Err(MsgDefError::Duplicate { name: name.to_owned() });
        }
        self.types.push(def);
        Ok(())
    }

    /// Resolves every reference to an index, refuses cycles and nesting deeper than
    /// [`MAX_DEPTH`], and computes each type's minimum wire size. Each type is visited once
    /// (memoised), so a schema whose types share children many times over costs its size, not
    /// the size of its expanded tree.
    fn resolve(&mut self) -> Result<(), MsgDefError> {
        for t in 0..self.types.len() {
            for f in 0..self.types[t].fields.len() {
                if let BaseType::Message(m, _) = &self.types[t].fields[f].base {
                    let Some(&i) = self.by_name.get(m) else {
                        return Err(MsgDefError::Undefined {
                            missing: m.clone(),
                            by: self.types[t].name.clone(),
                        });
                    };
                    if let BaseType::Message(_, index) = &mut self.types[t].fields[f].base {
                        *index = i;
                    }
                }
            }
        }
        #[derive(Clone, Copy, PartialEq)]
        enum Mark {
            New,
            Open,
            Done(usize), // height of the type's nesting tree
        }
        fn visit(
            defs: &mut Definitions,
            t: usize,
            marks: &mut [Mark],
            level: usize,
        ) -> Result<usize, MsgDefError> {
            match marks[t] {
                Mark::Done(h) if level + h <= MAX_DEPTH => return Ok(h),
                Mark::Open | Mark::Done(_) => {
                    return Err(MsgDefError::TooDeep { name: defs.types[t].name.clone() });
                }
                Mark::New if level > MAX_DEPTH => {
                    return Err(MsgDefError::TooDeep { name: defs.types[t].name.clone() });
                }
                Mark::New => {}
            }
            marks[t] = Mark::Open;
            let (mut height, mut size) = (0usize, 0usize);
            // The one primitive size inside, if there is one: None = none yet, Some(0) = mixed.
            let mut uniform: Option<usize> = None;
            let merge = |u: &mut Option<usize>, s: Option<usize>| {
                *u = match (*u, s) {
                    (_, None) | (Some(0), _) => Some(0),
                    (None, Some(s)) => Some(s),
                    (Some(a), Some(b)) => Some(if a == b { a } else { 0 }),
                };
            };
            for f in 0..defs.types[t].fields.len() {
                let (base, arity) = (defs.types[t].fields[f].base.clone(), defs.types[t].fields[f].arity);
                let one = match base {
                    BaseType::Primitive(p) => {
                        merge(&mut uniform, (arity != Arity::Sequence).then_some(p.size()));
                        p.size()
                    }
                    BaseType::String | BaseType::WString => {
                        merge(&mut uniform, None);
                        4
                    }
                    BaseType::Message(_, i) => {
                        height = height.max(1 + visit(defs, i, marks, level + 1)?);
                        // A fixed array of messages is not inlined (it is rare): not uniform.
                        merge(
                            &mut uniform,
                            if arity == Arity::Single { defs.types[i].uniform } else { None },
                        );
                        defs.types[i].min_size
                    }
                };
                size = size.saturating_add(match arity {
                    Arity::Single => one,
                    Arity::Fixed(n) => n.saturating_mul(one),
                    Arity::Sequence => 4,
                });
            }
            defs.types[t].min_size = size.max(1); // an empty message is one placeholder byte
            defs.types[t].uniform = uniform.filter(|&s| s > 0);
            if defs.types[t].uniform.is_some() {
                let mut at = 0usize;
                let mut offsets = Vec::with_capacity(defs.types[t].fields.len());
                for f in &defs.types[t].fields {
                    offsets.push(at);
                    let one = match f.base {
                        BaseType::Primitive(p) => p.size(),
                        BaseType::Message(_, i) => defs.types[i].min_size,
                        BaseType::String | BaseType::WString => unreachable!("not uniform"),
                    };
                    at = at.saturating_add(match f.arity {
                        Arity::Fixed(n) => n.saturating_mul(one),
                        _ => one,
                    });
                }
                defs.types[t].offsets = offsets;
            }
            marks[t] = Mark::Done(height);
            Ok(height)
        }
        let mut marks = vec![Mark::New; self.types.len()];
        visit(self, 0, &mut marks, 0).map(|_| ())
    }

    /// The top-level type.
    #[must_use]
    pub fn root(&self) -> &MessageDef {
        &self.types[0]
    }

    /// The definition of `name` (`pkg/Type` or `pkg/msg/Type`).
    #[must_use]
    pub fn get(&self, name: &str) -> Option<&MessageDef> {
        self.by_name.get(&normalise(name)).map(|&i| &self.types[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const POSE: &str = "# geometry_msgs/Pose
geometry_msgs/Point position
geometry_msgs/Quaternion orientation
================================================================================
MSG: geometry_msgs/msg/Point
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Quaternion
float64 x 0
float64 y 0
float64 z 0
float64 w 1
";

    #[test]
    fn parses_rosbag2_concatenations() {
        let d = Definitions::parse("geometry_msgs/msg/Pose", POSE).unwrap();
        assert_eq!(d.root().name, "geometry_msgs/Pose");
        assert_eq!(d.types.len(), 3);
        let q = d.get("geometry_msgs/msg/Quaternion").unwrap();
        assert_eq!(q.fields.len(), 4);
        assert_eq!(q.fields[3].name, "w");
        let pose = d.root();
        assert!(
            matches!(&pose.fields[0].base, BaseType::Message(name, i) if name == "geometry_msgs/Point" && d.types[*i].fields.len() == 3)
        );
        assert_eq!((pose.min_size, q.min_size), (56, 32));
        assert_eq!((pose.uniform, q.uniform), (Some(8), Some(8)));
    }

    #[test]
    fn arrays_constants_bounds_and_relative_names() {
        let text = "uint8 MODE_A=1\nstring<=8 label\nfloat64[9] k\nint32[<=3] s\nPoint2D[] p # same package\n\
             ================================================================================\nMSG: my_msgs/Point2D\nfloat64 x\nfloat64 y\n";
        let d = Definitions::parse("my_msgs/msg/Thing", text).unwrap();
        let f = &d.root().fields;
        assert_eq!(d.root().uniform, None, "strings and sequences are not uniform");
        assert_eq!(d.types[1].uniform, Some(8));
        assert_eq!(f.len(), 4, "the constant is not a field");
        assert_eq!((f[0].base.clone(), f[0].arity), (BaseType::String, Arity::Single));
        assert_eq!(f[1].arity, Arity::Fixed(9));
        assert_eq!(f[2].arity, Arity::Sequence);
        assert_eq!(
            (f[3].base.clone(), f[3].arity),
            (BaseType::Message("my_msgs/Point2D".into(), 1), Arity::Sequence)
        );
    }

    #[test]
    fn bad_definitions_are_typed_errors() {
        assert!(matches!(Definitions::parse("a/msg/A", "b/B x\n"), Err(MsgDefError::Undefined { .. })));
        assert!(matches!(
            Definitions::parse("a/msg/A", "float64\n"),
            Err(MsgDefError::Syntax { line: 1, .. })
        ));
        assert!(matches!(
            Definitions::parse("a/msg/A", "float64[99999999999] x\n"),
            Err(MsgDefError::Syntax { .. }) | Err(MsgDefError::ArrayTooLarge { .. })
        ));
        let cycle = "A child\n================================================================================\nMSG: a/A\nA again\n";
        assert!(matches!(
            Definitions::parse("a/msg/A", cycle),
            Err(MsgDefError::Duplicate { .. }) | Err(MsgDefError::TooDeep { .. })
        ));
        let self_ref = "B child\n================================================================================\nMSG: a/B\nB again\n";
        assert!(matches!(Definitions::parse("a/msg/A", self_ref), Err(MsgDefError::TooDeep { .. })));
    }

    #[test]
    fn shared_children_cost_their_size_not_their_expanded_tree() {
        // 30 levels, each type holding 40 fields of the next: 40^30 paths, 30 types.
        let sep = "================================================================================";
        let mut text = String::new();
        for level in 0..30 {
            if level > 0 {
                text.push_str(&format!("{sep}\nMSG: a/T{level}\n"));
            }
            for f in 0..40 {
                text.push_str(&format!("T{} f{f}\n", level + 1));
            }
        }
        text.push_str(&format!("{sep}\nMSG: a/T30\nfloat64 x\n"));
        let d = Definitions::parse("a/msg/T0", &text).unwrap();
        assert_eq!(d.types.len(), 31);
        assert_eq!(d.root().min_size, usize::MAX, "40^30 x 8 bytes saturates");
        let deeper = text.replace("MSG: a/T30\nfloat64 x\n", "MSG: a/T30\nT31 x\n")
            + &format!("{sep}\nMSG: a/T31\nT32 x\n{sep}\nMSG: a/T32\nT33 x\n{sep}\nMSG: a/T33\nuint8 x\n");
        assert!(matches!(Definitions::parse("a/msg/T0", &deeper), Err(MsgDefError::TooDeep { .. })));
    }
}
