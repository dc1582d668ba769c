//! A CDR message decoded against its definitions into a flat tree of values, fields looked up
//! by name or by a path resolved once. This is what lets pbvs read message versions it was not
//! written for (vision_msgs' `Detection2D` changed its fields between ROS 2 releases): it reads
//! fields by path, whatever surrounds them.
//!
//! A [`Decoder`] keeps its node buffer between messages, so decoding allocates nothing once the
//! buffer has grown to the largest message; strings and primitive arrays are not copied (they
//! are read from the payload when asked for). Every node but an array's header consumes at
//! least one payload byte, so the buffer is bounded by a small multiple of the payload.

use super::cdr::{CdrError, CdrReader};
use super::msgdef::{Arity, BaseType, Definitions, MessageDef, Primitive};

#[derive(Clone, Copy, Debug, PartialEq)]
enum Node {
    Bool(bool),
    Int(i64),
    UInt(u64),
    Float(f64),
    /// Body offset and length (without the NUL) of a string.
    Str {
        start: u32,
        len: u32,
    },
    /// A message of type `ty`; its fields are `nodes[first..first + fields]`.
    Message {
        ty: u32,
        first: u32,
    },
    /// `n` contiguous primitives from body offset `start`.
    Prims {
        prim: Primitive,
        start: u32,
        n: u32,
    },
    /// `len` strings or messages at `nodes[first..first + len]`.
    Array {
        first: u32,
        len: u32,
    },
    /// A field outside the decoder's [`Interest`]: checked and skipped, not kept.
    Skipped,
    /// A message of a uniform type (`MessageDef::uniform`: primitives of one size, contiguous
    /// from body offset `start`): its fields are read in place when asked for.
    Inline {
        ty: u32,
        start: u32,
    },
}

/// The fields a reader uses: per type, a mask of wanted fields (types with more than 64 fields
/// are wanted whole). Fields outside it are skipped on the wire (bounds still checked, nothing
/// kept): a `Detection2D`'s `PoseWithCovariance` is 344 bytes skipped in one step.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Interest {
    masks: Vec<u64>,
}

impl Interest {
    /// Every field of every type.
    #[must_use]
    pub fn all(defs: &Definitions) -> Self {
        Self { masks: vec![u64::MAX; defs.types.len()] }
    }

    /// The fields on `paths` (dotted names from the top-level type, through arrays into their
    /// elements); a path ending at a message wants all of it. Names not in the schema are
    /// ignored (the reader resolves its paths separately and reports what is missing).
    #[must_use]
    pub fn of(defs: &Definitions, paths: &[&str]) -> Self {
        fn everything(defs: &Definitions, masks: &mut [u64], ty: usize) {
            if masks[ty] == u64::MAX {
                return;
            }
            masks[ty] = u64::MAX;
            for f in &defs.types[ty].fields {
                if let BaseType::Message(_, t) = f.base {
                    everything(defs, masks, t);
                }
            }
        }
        let mut masks = vec![0u64; defs.types.len()];
        for path in paths {
            let mut ty = 0;
            let names: Vec<&str> = path.split('.').collect();
            for (i, name) in names.iter().enumerate() {
                let Some(k) = defs.types[ty].index_of(name) else { break };
                masks[ty] |= if k < 64 { 1 << k } else { u64::MAX };
                match defs.types[ty].fields[k].base {
                    BaseType::Message(_, t) if i + 1 == names.len() => everything(defs, &mut masks, t),
                    BaseType::Message(_, t) => ty = t,
                    _ => break,
                }
            }
        }
        for (m, def) in masks.iter_mut().zip(&defs.types) {
            if def.fields.len() > 64 && *m != 0 {
                *m = u64::MAX;
            }
        }
        Self { masks }
    }

    fn wants(&self, ty: usize, field: usize) -> bool {
        field >= 64 || self.masks[ty] >> field & 1 == 1
    }
}

/// Decodes CDR payloads, reusing its buffer.
#[derive(Clone, Debug, Default)]
pub struct Decoder {
    nodes: Vec<Node>,
}

/// One decoded value: a view into a [`Decoder`]'s buffer, the payload and the definitions.
#[derive(Clone, Copy, Debug)]
pub struct Value<'s> {
    defs: &'s Definitions,
    nodes: &'s [Node],
    body: &'s [u8],
    little: bool,
    at: usize,
    /// A field of an inline message: its node, made when asked for (`at` is then unused).
    made: Option<Node>,
}

/// The most values one decoded message may hold (strings, numbers, messages and arrays of them;
/// an array of primitives is one value): 8 Mi, 128 MiB of decoder memory. A sensor message pbvs
/// reads holds thousands.
pub const MAX_VALUES: usize = 1 << 23;

impl Decoder {
    /// An empty decoder.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Decodes a whole payload (encapsulation header included) as the schema's top-level type.
    ///
    /// # Errors
    /// A [`CdrError`]: a bad header, a truncated payload, a length that does not fit, a bad
    /// string, a payload over 4 GiB.
    pub fn decode<'s>(&'s mut self, defs: &'s Definitions, payload: &'s [u8]) -> Result<Value<'s>, CdrError> {
        self.decode_some(defs, payload, None)
    }

    /// Decodes the fields of `interest` only (every other field is skipped on the wire, its
    /// bounds checked): what a reader that needs a few fields of a large message does.
    ///
    /// # Errors
    /// As [`Decoder::decode`].
    pub fn decode_with<'s>(
        &'s mut self,
        defs: &'s Definitions,
        payload: &'s [u8],
        interest: &Interest,
    ) -> Result<Value<'s>, CdrError> {
        self.decode_some(defs, payload, Some(interest))
    }

    fn decode_some<'s>(
        &'s mut self,
        defs: &'s Definitions,
        payload: &'s [u8],
        interest: Option<&Interest>,
    ) -> Result<Value<'s>, CdrError> {
        if u32::try_from(payload.len()).is_err() {
            return Err(CdrError::TooLarge(payload.len()));
        }
        self.nodes.clear();
        let mut r = CdrReader::new(payload)?;
        self.nodes.push(Node::Bool(false));
        let root = self.message(defs, 0, &mut r, interest)?;
        self.nodes[0] = root;
        Ok(Value { defs, nodes: &self.nodes, body: r.body(), little: r.little_endian(), at: 0, made: None })
    }

    /// Room for `n` more values, refused beyond [`MAX_VALUES`] before anything is allocated: a
    /// sequence's length is bounded by the bytes left (at the element's smallest wire size), but
    /// an element that takes a few bytes on the wire may hold many values.
    fn reserve(&mut self, n: usize) -> Result<usize, CdrError> {
        let first = self.nodes.len();
        if n > MAX_VALUES - first.min(MAX_VALUES) {
            return Err(CdrError::TooManyValues { limit: MAX_VALUES });
        }
        // Doubling, as `resize` would, but never past the bound.
        let want = first + n;
        if want > self.nodes.capacity() {
            let grown = (2 * self.nodes.capacity()).clamp(want, MAX_VALUES);
            self.nodes.reserve_exact(grown - first);
        }
        self.nodes.resize(want, Node::Bool(false));
        Ok(first)
    }

    fn message(
        &mut self,
        defs: &Definitions,
        ty: usize,
        r: &mut CdrReader<'_>,
        interest: Option<&Interest>,
    ) -> Result<Node, CdrError> {
        let def = &defs.types[ty];
        let first = self.reserve(def.fields.len())?;
        if def.fields.is_empty() {
            r.u8()?; // an empty message is one placeholder byte on the wire
        }
        for (k, f) in def.fields.iter().enumerate() {
            if interest.is_some_and(|i| !i.wants(ty, k)) {
                skip_field(defs, r, &f.base, f.arity)?;
                self.nodes[first + k] = Node::Skipped;
                continue;
            }
            let node = match f.arity {
                Arity::Single => self.one(defs, r, &f.base, interest)?,
                Arity::Fixed(n) => {
                    // A fixed array must fit too (its length comes from the schema, not the payload).
                    if n.saturating_mul(min_size(defs, &f.base)) > r.remaining() {
                        return Err(CdrError::Length {
                            at: r.position(),
                            claimed: n as u64,
                            element_bytes: min_size(defs, &f.base),
                            available: r.remaining(),
                        });
                    }
                    self.many(defs, r, &f.base, n, interest)?
                }
                Arity::Sequence => {
                    let n = r.sequence_len(min_size(defs, &f.base))?;
                    self.many(defs, r, &f.base, n, interest)?
                }
            };
            self.nodes[first + k] = node;
        }
        Ok(Node::Message { ty: ty as u32, first: first as u32 })
    }

    fn one(
        &mut self,
        defs: &Definitions,
        r: &mut CdrReader<'_>,
        base: &BaseType,
        interest: Option<&Interest>,
    ) -> Result<Node, CdrError> {
        match base {
            BaseType::Primitive(p) => primitive(r, *p),
            BaseType::String => {
                let s = r.string()?;
                // The string's bytes end where the reader stands (minus the NUL, if any).
                let end = r.position() - usize::from(!s.is_empty());
                Ok(Node::Str { start: (end - s.len()) as u32, len: s.len() as u32 })
            }
            BaseType::WString => Err(CdrError::Unsupported("wstring")),
            BaseType::Message(_, ty) => match defs.types[*ty].uniform {
                Some(size) => {
                    let def = &defs.types[*ty];
                    r.align(size)?;
                    let start = r.position();
                    r.skip_primitives(size, def.min_size / size)?;
                    Ok(Node::Inline { ty: *ty as u32, start: start as u32 })
                }
                None => self.message(defs, *ty, r, interest),
            },
        }
    }

    fn many(
        &mut self,
        defs: &Definitions,
        r: &mut CdrReader<'_>,
        base: &BaseType,
        n: usize,
        interest: Option<&Interest>,
    ) -> Result<Node, CdrError> {
        if let BaseType::Primitive(p) = base {
            if n > 0 {
                r.align(p.size())?;
            }
            let start = r.position();
            r.skip_primitives(p.size(), n)?;
            return Ok(Node::Prims { prim: *p, start: start as u32, n: n as u32 });
        }
        let first = self.reserve(n)?;
        for k in 0..n {
            self.nodes[first + k] = self.one(defs, r, base, interest)?;
        }
        Ok(Node::Array { first: first as u32, len: n as u32 })
    }
}

/// Skips one field on the wire, checking every length as decoding does; a type of uniform
/// primitives (a pose, a covariance) is skipped in one step.
fn skip_field(
    defs: &Definitions,
    r: &mut CdrReader<'_>,
    base: &BaseType,
    arity: Arity,
) -> Result<(), CdrError> {
    let n = match arity {
        Arity::Single => 1,
        Arity::Fixed(n) => {
            if n.saturating_mul(min_size(defs, base)) > r.remaining() {
                return Err(CdrError::Length {
                    at: r.position(),
                    claimed: n as u64,
                    element_bytes: min_size(defs, base),
                    available: r.remaining(),
                });
            }
            n
        }
        Arity::Sequence => r.sequence_len(min_size(defs, base))?,
    };
    match base {
        BaseType::Primitive(p) => r.skip_primitives(p.size(), n),
        BaseType::Message(_, ty) if defs.types[*ty].uniform.is_some() => {
            let def = &defs.types[*ty];
            let size = def.uniform.expect("checked");
            r.skip_primitives(size, n.saturating_mul(def.min_size / size))
        }
        _ => {
            for _ in 0..n {
                skip_one(defs, r, base)?;
            }
            Ok(())
        }
    }
}

fn skip_one(defs: &Definitions, r: &mut CdrReader<'_>, base: &BaseType) -> Result<(), CdrError> {
    match base {
        BaseType::Primitive(p) => r.skip_primitives(p.size(), 1),
        BaseType::String => r.skip_string(),
        BaseType::WString => Err(CdrError::Unsupported("wstring")),
        BaseType::Message(_, ty) => {
            let def = &defs.types[*ty];
            if def.fields.is_empty() {
                return r.u8().map(|_| ());
            }
            for f in &def.fields {
                skip_field(defs, r, &f.base, f.arity)?;
            }
            Ok(())
        }
    }
}

/// The fewest bytes one value of this base type takes on the wire (alignment ignored).
fn min_size(defs: &Definitions, base: &BaseType) -> usize {
    match base {
        BaseType::Primitive(p) => p.size(),
        BaseType::String | BaseType::WString => 4,
        BaseType::Message(_, ty) => defs.types[*ty].min_size,
    }
}

fn primitive(r: &mut CdrReader<'_>, p: Primitive) -> Result<Node, CdrError> {
    Ok(match p {
        Primitive::Bool => Node::Bool(r.u8()? != 0),
        Primitive::Byte | Primitive::UInt8 => Node::UInt(u64::from(r.u8()?)),
        Primitive::Char | Primitive::Int8 => Node::Int(i64::from(r.u8()? as i8)),
        Primitive::Int16 => Node::Int(i64::from(r.i16()?)),
        Primitive::UInt16 => Node::UInt(u64::from(r.u16()?)),
        Primitive::Int32 => Node::Int(i64::from(r.i32()?)),
        Primitive::UInt32 => Node::UInt(u64::from(r.u32()?)),
        Primitive::Int64 => Node::Int(r.i64()?),
        Primitive::UInt64 => Node::UInt(r.u64()?),
        Primitive::Float32 => Node::Float(f64::from(r.f32()?)),
        Primitive::Float64 => Node::Float(r.f64()?),
    })
}

/// A 64-bit integer's bits, read exactly (not through `f64`).
fn read_i64(bytes: &[u8], little: bool) -> i64 {
    let a = bytes.try_into().expect("8 bytes");
    if little { i64::from_le_bytes(a) } else { i64::from_be_bytes(a) }
}

/// One primitive of an array as `f64` (a bool is 0 or 1).
fn read_prim(bytes: &[u8], prim: Primitive, little: bool) -> f64 {
    macro_rules! num {
        ($ty:ty) => {{
            let a = bytes.try_into().expect("sized by the caller");
            (if little { <$ty>::from_le_bytes(a) } else { <$ty>::from_be_bytes(a) }) as f64
        }};
    }
    match prim {
        Primitive::Bool | Primitive::Byte | Primitive::UInt8 => f64::from(bytes[0]),
        Primitive::Char | Primitive::Int8 => f64::from(bytes[0] as i8),
        Primitive::Int16 => num!(i16),
        Primitive::UInt16 => num!(u16),
        Primitive::Int32 => num!(i32),
        Primitive::UInt32 => num!(u32),
        Primitive::Int64 => num!(i64),
        Primitive::UInt64 => num!(u64),
        Primitive::Float32 => num!(f32),
        Primitive::Float64 => num!(f64),
    }
}

impl<'s> Value<'s> {
    fn node(&self) -> Node {
        self.made.unwrap_or(self.nodes[self.at])
    }

    fn with(&self, at: usize) -> Self {
        Self { at, made: None, ..*self }
    }

    /// The definition of a message value.
    #[must_use]
    pub fn message_def(&self) -> Option<&'s MessageDef> {
        match self.node() {
            Node::Message { ty, .. } | Node::Inline { ty, .. } => Some(&self.defs.types[ty as usize]),
            _ => None,
        }
    }

    /// The `k`-th field of `node` (a message), as a node.
    fn child(&self, node: Node, k: usize) -> Option<Node> {
        match node {
            Node::Message { ty, first } if k < self.defs.types[ty as usize].fields.len() => {
                Some(self.nodes[first as usize + k])
            }
            Node::Inline { ty, start } => {
                let def = &self.defs.types[ty as usize];
                let f = def.fields.get(k)?;
                let at = start as usize + def.offsets[k];
                Some(match (&f.base, f.arity) {
                    (BaseType::Primitive(p), Arity::Single) => {
                        let bytes = &self.body[at..at + p.size()];
                        match p {
                            Primitive::Bool => Node::Bool(bytes[0] != 0),
                            Primitive::Float32 | Primitive::Float64 => {
                                Node::Float(read_prim(bytes, *p, self.little))
                            }
                            Primitive::Int64 => Node::Int(read_i64(bytes, self.little)),
                            Primitive::UInt64 => Node::UInt(read_i64(bytes, self.little) as u64),
                            Primitive::Int8 | Primitive::Char | Primitive::Int16 | Primitive::Int32 => {
                                Node::Int(read_prim(bytes, *p, self.little) as i64)
                            }
                            _ => Node::UInt(read_prim(bytes, *p, self.little) as u64),
                        }
                    }
                    (BaseType::Primitive(p), Arity::Fixed(n)) => {
                        Node::Prims { prim: *p, start: at as u32, n: n as u32 }
                    }
                    (BaseType::Message(_, t), _) => Node::Inline { ty: *t as u32, start: at as u32 },
                    _ => unreachable!("uniform types hold no string and no sequence"),
                })
            }
            _ => None,
        }
    }

    /// The `k`-th field of a message.
    #[must_use]
    pub fn field_at(&self, k: usize) -> Option<Self> {
        self.child(self.node(), k).map(|n| Self { made: Some(n), ..*self })
    }

    /// The `float64` at byte `offset` inside a message of a uniform type (see
    /// [`uniform_offset`]), read in place.
    #[must_use]
    pub fn inline_f64(&self, offset: usize) -> Option<f64> {
        match self.node() {
            Node::Inline { ty, start } if offset + 8 <= self.defs.types[ty as usize].min_size => {
                let at = start as usize + offset;
                Some(read_prim(&self.body[at..at + 8], Primitive::Float64, self.little))
            }
            _ => None,
        }
    }

    /// The field `name` of a message.
    #[must_use]
    pub fn field(&self, name: &str) -> Option<Self> {
        self.message_def()?.index_of(name).and_then(|k| self.field_at(k))
    }

    /// The value at a dotted path of field names (`bbox.center.position.x`).
    #[must_use]
    pub fn path(&self, path: &str) -> Option<Self> {
        path.split('.').try_fold(*self, |v, name| v.field(name))
    }

    /// The value at a path of field indices (see [`resolve_path`]).
    #[must_use]
    pub fn at(&self, path: &[usize]) -> Option<Self> {
        let mut node = self.node();
        for &k in path {
            node = self.child(node, k)?;
        }
        Some(Self { made: Some(node), ..*self })
    }

    /// A number as `f64` (any numeric type; a bool is 0 or 1).
    #[must_use]
    pub fn as_f64(&self) -> Option<f64> {
        match self.node() {
            Node::Float(v) => Some(v),
            Node::Int(v) => Some(v as f64),
            Node::UInt(v) => Some(v as f64),
            Node::Bool(b) => Some(f64::from(u8::from(b))),
            _ => None,
        }
    }

    /// An integer as `i64` (signed, or unsigned within range).
    #[must_use]
    pub fn as_i64(&self) -> Option<i64> {
        match self.node() {
            Node::Int(v) => Some(v),
            Node::UInt(v) => i64::try_from(v).ok(),
            _ => None,
        }
    }

    /// A string.
    #[must_use]
    pub fn as_str(&self) -> Option<&'s str> {
        match self.node() {
            Node::Str { start, len } => {
                let bytes = &self.body[start as usize..(start + len) as usize];
                Some(std::str::from_utf8(bytes).expect("checked when decoded"))
            }
            _ => None,
        }
    }

    /// The number of elements of an array or sequence.
    #[must_use]
    pub fn count(&self) -> Option<usize> {
        match self.node() {
            Node::Prims { n, .. } => Some(n as usize),
            Node::Array { len, .. } => Some(len as usize),
            _ => None,
        }
    }

    /// The `k`-th element of an array of strings or messages.
    #[must_use]
    pub fn element(&self, k: usize) -> Option<Self> {
        match self.node() {
            Node::Array { first, len } if k < len as usize => Some(self.with(first as usize + k)),
            _ => None,
        }
    }

    /// The elements of an array of strings or messages.
    pub fn elements(&self) -> impl Iterator<Item = Self> + 's {
        let this = *self;
        let n = match self.node() {
            Node::Array { len, .. } => len as usize,
            _ => 0,
        };
        (0..n).filter_map(move |k| this.element(k))
    }

    /// The bytes of a `uint8[]`, `byte[]` or `int8[]` array, borrowed from the payload (no copy:
    /// an image's data).
    #[must_use]
    pub fn bytes(&self) -> Option<&'s [u8]> {
        match self.node() {
            Node::Prims {
                prim: Primitive::UInt8 | Primitive::Byte | Primitive::Int8 | Primitive::Char,
                start,
                n,
            } => Some(&self.body[start as usize..start as usize + n as usize]),
            _ => None,
        }
    }

    /// The elements of an array of numbers as `f64` (empty for anything else).
    pub fn floats(&self) -> impl Iterator<Item = f64> + 's {
        let (prim, start, n) = match self.node() {
            Node::Prims { prim, start, n } => (prim, start as usize, n as usize),
            _ => (Primitive::UInt8, 0, 0),
        };
        let (body, little, size) = (self.body, self.little, prim.size());
        (0..n).map(move |k| read_prim(&body[start + k * size..start + (k + 1) * size], prim, little))
    }
}

/// The byte offset of the `float64` at `path` inside type `ty` when `ty` is uniform (every
/// value inside of one size, contiguous): what [`Value::inline_f64`] reads.
#[must_use]
pub fn uniform_offset(defs: &Definitions, ty: usize, path: &str) -> Option<usize> {
    defs.types[ty].uniform?;
    let (mut t, mut offset) = (ty, 0);
    let names: Vec<&str> = path.split('.').collect();
    for (i, name) in names.iter().enumerate() {
        let def = &defs.types[t];
        let k = def.index_of(name)?;
        offset += def.offsets[k];
        match (&def.fields[k].base, def.fields[k].arity) {
            (BaseType::Message(_, next), Arity::Single) if i + 1 < names.len() => t = *next,
            (BaseType::Primitive(Primitive::Float64), Arity::Single) if i + 1 == names.len() => {
                return Some(offset);
            }
            _ => return None,
        }
    }
    None
}

/// Resolves a dotted path of field names from message type `ty` to field indices, once, so a
/// reader that looks up the same field in every message compares no strings per message.
/// Returns the indices and the type the path ends in (`None` if not a message).
#[must_use]
pub fn resolve_path(defs: &Definitions, ty: usize, path: &str) -> Option<(Vec<usize>, Option<usize>)> {
    let mut indices = Vec::new();
    let mut current = Some(ty);
    for name in path.split('.') {
        let def = &defs.types[current?];
        let k = def.index_of(name)?;
        indices.push(k);
        current = match (&def.fields[k].base, def.fields[k].arity) {
            (BaseType::Message(_, t), Arity::Single) => Some(*t),
            (BaseType::Message(_, t), _) => Some(*t), // an array: the caller indexes it, then goes on
            _ => None,
        };
    }
    Some((indices, current))
}

#[cfg(test)]
mod tests {
    use super::super::cdr::CdrWriter;
    use super::*;

    const DETECTIONS: &str = "std_msgs/Header header\nDetection2D[] detections\n\
================================================================================\nMSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n\
================================================================================\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n\
================================================================================\nMSG: vision_msgs/Detection2D\nObjectHypothesis[] results\nfloat64[2] center\n\
================================================================================\nMSG: vision_msgs/ObjectHypothesis\nstring class_id\nfloat64 score\n";

    fn payload() -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.i32(12);
        w.u32(500);
        w.string("camera");
        w.sequence_len(2);
        for (id, u, v) in [("0", 400.5, 300.25), ("3", 10.0, 20.0)] {
            w.sequence_len(1);
            w.string(id);
            w.f64(0.9);
            w.f64(u);
            w.f64(v);
        }
        w.finish()
    }

    #[test]
    fn decodes_nested_messages_by_path() {
        let defs = Definitions::parse("vision_msgs/msg/Detection2DArray", DETECTIONS).unwrap();
        let bytes = payload();
        let mut decoder = Decoder::new();
        let m = decoder.decode(&defs, &bytes).unwrap();
        assert_eq!(m.path("header.stamp.sec").and_then(|v| v.as_i64()), Some(12));
        assert_eq!(m.path("header.frame_id").and_then(|v| v.as_str()), Some("camera"));
        let d = m.field("detections").unwrap();
        assert_eq!(d.count(), Some(2));
        assert_eq!(
            d.element(1).unwrap().field("center").unwrap().floats().collect::<Vec<_>>(),
            vec![10.0, 20.0]
        );
        let class = d.element(1).unwrap().field("results").unwrap().element(0).unwrap().field("class_id");
        assert_eq!(class.and_then(|v| v.as_str()), Some("3"));
        let (path, _) = resolve_path(&defs, 0, "header.stamp.nanosec").unwrap();
        assert_eq!(path, vec![0, 0, 1]);
        assert_eq!(m.at(&path).and_then(|v| v.as_i64()), Some(500));
        assert!(resolve_path(&defs, 0, "header.nope").is_none());
    }

    #[test]
    fn every_truncation_is_a_typed_error() {
        let defs = Definitions::parse("vision_msgs/msg/Detection2DArray", DETECTIONS).unwrap();
        let bytes = payload();
        let mut decoder = Decoder::new();
        for n in 0..bytes.len() {
            assert!(decoder.decode(&defs, &bytes[..n]).is_err(), "prefix of {n} bytes decoded");
        }
        assert!(decoder.decode(&defs, &bytes).is_ok());
    }

    #[test]
    fn big_endian_payloads_read_the_same() {
        let defs = Definitions::parse("a/msg/A", "uint16 a\nfloat64[] b\nstring c\nint8 d\n").unwrap();
        let mut be = vec![0, 0, 0, 0];
        be.extend_from_slice(&7u16.to_be_bytes());
        be.extend_from_slice(&[0, 0]); // pad to 4
        be.extend_from_slice(&2u32.to_be_bytes());
        be.extend_from_slice(&1.5f64.to_be_bytes()); // body offset 8: aligned
        be.extend_from_slice(&(-2.0f64).to_be_bytes());
        be.extend_from_slice(&3u32.to_be_bytes());
        be.extend_from_slice(b"hi\0");
        be.push(0xff);
        let mut decoder = Decoder::new();
        let m = decoder.decode(&defs, &be).unwrap();
        assert_eq!(m.field("a").and_then(|v| v.as_i64()), Some(7));
        assert_eq!(m.field("b").unwrap().floats().collect::<Vec<_>>(), vec![1.5, -2.0]);
        assert_eq!(m.field("c").and_then(|v| v.as_str()), Some("hi"));
        assert_eq!(m.field("d").and_then(|v| v.as_i64()), Some(-1));
    }

    #[test]
    fn a_sequence_count_larger_than_the_payload_is_refused_before_allocating() {
        let defs = Definitions::parse("a/msg/A", "B[] many\n================================================================================\nMSG: a/B\nfloat64 x\nfloat64 y\n").unwrap();
        let mut w = CdrWriter::new();
        w.sequence_len(u32::MAX as usize);
        w.f64(1.0);
        let bytes = w.finish();
        let mut decoder = Decoder::new();
        assert!(
            matches!(decoder.decode(&defs, &bytes), Err(CdrError::Length { claimed, .. }) if claimed == u64::from(u32::MAX))
        );
        assert!(decoder.nodes.capacity() < 16);
    }

    /// A sequence of a type that is small on the wire but holds many values (an empty message
    /// is one byte and one value): 9 MB of zeros would be 9 M values, 144 MB of decoder memory
    /// (a 200 MB message 3.9 GB). Refused before allocating, at the bound; a message under the
    /// bound decodes.
    #[test]
    fn a_message_of_more_values_than_the_bound_is_refused_before_allocating() {
        let schema = "W[] many\n================================================================================\nMSG: a/W\nE a\nE b\nE c\nE d\nE e\nE f\nE g\nE h\n================================================================================\nMSG: a/E\n";
        let defs = Definitions::parse("a/msg/A", schema).unwrap();
        let payload = |elements: usize| {
            let mut bytes = vec![0, 1, 0, 0];
            bytes.extend_from_slice(&(elements as u32).to_le_bytes());
            bytes.resize(bytes.len() + elements * 8, 0);
            bytes
        };
        let mut decoder = Decoder::new();
        // 9 values an element (the element and its eight empty messages) and one for the array
        let fits = (MAX_VALUES - 2) / 9;
        assert!(decoder.decode(&defs, &payload(fits)).is_ok());
        let mut decoder = Decoder::new();
        let err = decoder.decode(&defs, &payload(fits + 1)).unwrap_err();
        assert_eq!(err, CdrError::TooManyValues { limit: MAX_VALUES });
        assert!(decoder.nodes.capacity() <= MAX_VALUES, "{}", decoder.nodes.capacity());
    }

    /// A sequence's refusal names elements, not bytes.
    #[test]
    fn a_sequence_length_error_names_elements_and_their_size() {
        let defs = Definitions::parse("a/msg/A", "float64[] b\n").unwrap();
        let mut w = CdrWriter::new();
        w.sequence_len(4);
        w.f64(1.0);
        let err = Decoder::new().decode(&defs, &w.finish()).unwrap_err();
        let text = err.to_string();
        assert!(text.contains("4 elements") && text.contains("32 bytes (8 each)"), "{text}");
    }
}
