//! The body's JSON as a tree that keeps every object member in order,
//! duplicates included, and typed readers over it that name the field at
//! fault by its path and word every error in the schema's terms.
//!
//! Why not serde's derive straight onto the body types: a derived struct also
//! deserializes from an array (`"start": [0, 0]`), its errors name Rust types
//! (`struct MapBody`) and leave `field` empty for a missing or duplicated key
//! at the top, and `serde_json::Value` keeps only the last of two equal keys.

use crate::service::error::ApiError;
use serde::de::{Deserialize, Deserializer, MapAccess, SeqAccess, Visitor};
use std::fmt;

/// A JSON value. Integers are kept apart from other numbers so that `3.0`
/// is not taken for a count; `i128` holds every `u64` and `i64`.
#[derive(Clone, Debug, PartialEq)]
pub enum Json {
    Null,
    Bool(bool),
    Int(i128),
    Float(f64),
    Str(String),
    Array(Vec<Json>),
    /// Members in document order, a repeated key repeated.
    Object(Vec<(String, Json)>),
}

impl Json {
    /// What the value is, as an error message says it.
    fn kind(&self) -> &'static str {
        match self {
            Json::Null => "null",
            Json::Bool(_) => "a boolean",
            Json::Int(_) => "an integer",
            Json::Float(_) => "a fractional or out-of-range number",
            Json::Str(_) => "a string",
            Json::Array(_) => "an array",
            Json::Object(_) => "an object",
        }
    }
}

impl<'de> Deserialize<'de> for Json {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Json, D::Error> {
        deserializer.deserialize_any(JsonVisitor)
    }
}

struct JsonVisitor;

impl<'de> Visitor<'de> for JsonVisitor {
    type Value = Json;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a JSON value")
    }

    fn visit_unit<E>(self) -> Result<Json, E> {
        Ok(Json::Null)
    }

    fn visit_bool<E>(self, v: bool) -> Result<Json, E> {
        Ok(Json::Bool(v))
    }

    fn visit_i64<E>(self, v: i64) -> Result<Json, E> {
        Ok(Json::Int(v.into()))
    }

    fn visit_u64<E>(self, v: u64) -> Result<Json, E> {
        Ok(Json::Int(v.into()))
    }

    fn visit_f64<E>(self, v: f64) -> Result<Json, E> {
        Ok(Json::Float(v))
    }

    fn visit_str<E>(self, v: &str) -> Result<Json, E> {
        Ok(Json::Str(v.to_owned()))
    }

    fn visit_string<E>(self, v: String) -> Result<Json, E> {
        Ok(Json::Str(v))
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Json, A::Error> {
        let mut items = Vec::new();
        while let Some(item) = seq.next_element()? {
            items.push(item);
        }
        Ok(Json::Array(items))
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Json, A::Error> {
        let mut members = Vec::new();
        while let Some((key, value)) = map.next_entry::<String, Json>()? {
            members.push((key, value));
        }
        Ok(Json::Object(members))
    }
}

/// Parses a whole body: one JSON value and nothing after it but whitespace.
/// serde_json's nesting limit (128) bounds the depth, so no input can
/// exhaust the stack here or when the tree is dropped.
pub fn parse(bytes: &[u8]) -> Result<Json, ApiError> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    Json::deserialize(&mut de)
        .and_then(|value| de.end().map(|()| value))
        .map_err(|e| ApiError::bad_request("malformed_json", format!("the body is not valid JSON: {e}")))
}

/// Where a value sits in the body, as `field` names it: `agents[2].start.x`.
#[derive(Clone, Debug, Default)]
pub struct At(String);

impl At {
    pub fn root() -> At {
        At(String::new())
    }

    pub fn key(&self, key: &str) -> At {
        if self.0.is_empty() {
            At(key.to_owned())
        } else {
            At(format!("{}.{key}", self.0))
        }
    }

    pub fn index(&self, i: usize) -> At {
        At(format!("{}[{i}]", self.0))
    }

    /// The path, or None for the body itself.
    pub fn field(&self) -> Option<&str> {
        (!self.0.is_empty()).then_some(self.0.as_str())
    }

    /// An `invalid_body` error here: "`field`: message" (or "the body: …").
    pub fn error(&self, code: &str, message: impl fmt::Display) -> ApiError {
        match self.field() {
            Some(f) => ApiError::bad_request(code, format!("`{f}`: {message}")).with_field(f),
            None => ApiError::bad_request(code, format!("the body: {message}")),
        }
    }

    /// Well-formed but not plannable here (422), naming this field.
    pub fn unprocessable(&self, code: &str, message: impl fmt::Display) -> ApiError {
        let mut e = self.error(code, message);
        e.status = axum::http::StatusCode::UNPROCESSABLE_ENTITY;
        e
    }

    fn wrong(&self, expected: &str, found: &Json) -> ApiError {
        self.error("invalid_body", format!("expected {expected}, found {}", found.kind()))
    }
}

/// An object whose keys were all checked against the schema's.
pub struct Object<'a> {
    at: At,
    members: &'a [(String, Json)],
    expected: &'static str,
}

/// `value` as an object with only `keys`, each at most once. `expected`
/// describes it in the schema's words for every error about it.
pub fn object<'a>(value: &'a Json, at: &At, expected: &'static str, keys: &[&str]) -> Result<Object<'a>, ApiError> {
    let Json::Object(members) = value else {
        return Err(at.wrong(expected, value));
    };
    for (i, (key, _)) in members.iter().enumerate() {
        if !keys.contains(&key.as_str()) {
            let offered: Vec<String> = keys.iter().map(|k| format!("`{k}`")).collect();
            return Err(at
                .key(key)
                .error("unknown_field", format!("unknown field; {expected} takes only {}", offered.join(", "))));
        }
        // Only known keys get this far, so the scan is over a handful of members.
        if members[..i].iter().any(|(earlier, _)| earlier == key) {
            return Err(at.key(key).error("duplicate_field", "given more than once"));
        }
    }
    Ok(Object { at: at.clone(), members, expected })
}

impl<'a> Object<'a> {
    fn get(&self, key: &str) -> Option<&'a Json> {
        self.members.iter().find(|(k, _)| k == key).map(|(_, v)| v)
    }

    /// An optional member: None when absent or null (proto3's JSON form reads null as unset).
    pub fn optional(&self, key: &str) -> Option<(&'a Json, At)> {
        match self.get(key) {
            None | Some(Json::Null) => None,
            Some(v) => Some((v, self.at.key(key))),
        }
    }

    /// A required member; its absence names it.
    pub fn required(&self, key: &str) -> Result<(&'a Json, At), ApiError> {
        let at = self.at.key(key);
        match self.get(key) {
            Some(v) => Ok((v, at)),
            None => Err(at.error("invalid_body", format!("missing; {} needs it", self.expected))),
        }
    }
}

pub fn array<'a>(value: &'a Json, at: &At, expected: &str) -> Result<&'a [Json], ApiError> {
    match value {
        Json::Array(items) => Ok(items),
        other => Err(at.wrong(expected, other)),
    }
}

pub fn string<'a>(value: &'a Json, at: &At) -> Result<&'a str, ApiError> {
    match value {
        Json::Str(s) => Ok(s),
        other => Err(at.wrong("a string", other)),
    }
}

pub fn boolean(value: &Json, at: &At) -> Result<bool, ApiError> {
    match value {
        Json::Bool(b) => Ok(*b),
        other => Err(at.wrong("true or false", other)),
    }
}

/// A signed 64-bit integer (a coordinate: off-map values are the range check's to name).
pub fn integer(value: &Json, at: &At) -> Result<i64, ApiError> {
    match value {
        Json::Int(i) => {
            i64::try_from(*i).map_err(|_| at.error("invalid_body", "expected a 64-bit integer, found one out of range"))
        }
        other => Err(at.wrong("an integer", other)),
    }
}

/// A count or seed: an integer from 0 to 2^64 - 1.
pub fn unsigned(value: &Json, at: &At) -> Result<u64, ApiError> {
    match value {
        Json::Int(i) if *i < 0 => {
            Err(at.error("invalid_body", "expected a non-negative integer, found a negative one"))
        }
        Json::Int(i) => u64::try_from(*i)
            .map_err(|_| at.error("invalid_body", "expected an integer below 2^64, found a larger one")),
        other => Err(at.wrong("a non-negative integer", other)),
    }
}

/// Any JSON number (serde_json refuses the ones past f64's range).
pub fn number(value: &Json, at: &At) -> Result<f64, ApiError> {
    match value {
        Json::Int(i) => Ok(*i as f64),
        Json::Float(f) => Ok(*f),
        other => Err(at.wrong("a number", other)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tree(text: &str) -> Json {
        parse(text.as_bytes()).expect("valid JSON")
    }

    #[test]
    fn keeps_repeated_keys_and_tells_integers_from_numbers() {
        assert_eq!(
            tree(r#"{"a": 1, "a": 2.5}"#),
            Json::Object(vec![("a".into(), Json::Int(1)), ("a".into(), Json::Float(2.5))])
        );
        assert_eq!(tree("18446744073709551615"), Json::Int(u64::MAX.into()));
        assert_eq!(tree("-9223372036854775808"), Json::Int(i64::MIN.into()));
    }

    #[test]
    fn refuses_trailing_text_and_deep_nesting() {
        assert_eq!(parse(b"{} x").unwrap_err().body.code, "malformed_json");
        let deep = "[".repeat(100_000);
        assert_eq!(parse(deep.as_bytes()).unwrap_err().body.code, "malformed_json");
    }

    #[test]
    fn object_checks_shape_keys_and_repeats_with_paths() {
        let at = At::root().key("map");
        let e = object(&tree("[1, 2]"), &at, "an object with `rows`", &["rows"]).err().unwrap();
        assert_eq!((e.body.code.as_str(), e.body.field.as_deref()), ("invalid_body", Some("map")));
        assert!(e.body.message.contains("expected an object with `rows`, found an array"), "{}", e.body.message);
        let e = object(&tree(r#"{"rows": 1, "rows": 2}"#), &at, "x", &["rows"]).err().unwrap();
        assert_eq!((e.body.code.as_str(), e.body.field.as_deref()), ("duplicate_field", Some("map.rows")));
        let e = object(&tree(r#"{"cols": 1}"#), &at, "x", &["rows"]).err().unwrap();
        assert_eq!((e.body.code.as_str(), e.body.field.as_deref()), ("unknown_field", Some("map.cols")));
        let v = tree("{}");
        let o = object(&v, &at, "x", &["rows"]).ok().unwrap();
        let e = o.required("rows").unwrap_err();
        assert_eq!(e.body.field.as_deref(), Some("map.rows"));
    }

    #[test]
    fn scalar_readers_refuse_near_misses() {
        let at = At::root().key("n");
        assert!(unsigned(&Json::Int(-1), &at).is_err());
        assert!(unsigned(&Json::Float(3.0), &at).is_err());
        assert!(integer(&Json::Int(i128::from(u64::MAX)), &at).is_err());
        assert_eq!(number(&Json::Int(2), &at).unwrap(), 2.0);
        assert!(string(&Json::Null, &at).is_err());
        assert!(boolean(&Json::Int(1), &at).is_err());
    }
}
