//! Rejects NaN and infinite numbers anywhere inside a message, whatever its shape, by walking it
//! with a serde serializer that writes nothing.

use serde::Serialize;
use serde::ser;

#[derive(Debug)]
pub struct NotFinite(pub String);

impl std::fmt::Display for NotFinite {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for NotFinite {}
impl ser::Error for NotFinite {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        Self(msg.to_string())
    }
}

/// `Err` names the first non-finite field (by its path) when there is one.
pub fn check<T: Serialize + ?Sized>(value: &T) -> Result<(), NotFinite> {
    check_within(value, f64::INFINITY)
}

/// As [`check`], and also `Err` for the first finite number beyond `±limit` (a message's
/// sanity bound: finite but absurd values such as 1e308 must not reach a learner).
pub fn check_within<T: Serialize + ?Sized>(value: &T, limit: f64) -> Result<(), NotFinite> {
    value.serialize(&mut Walker {
        path: Vec::new(),
        limit,
    })
}

struct Walker {
    path: Vec<String>,
    limit: f64,
}

impl Walker {
    fn float(&self, v: f64) -> Result<(), NotFinite> {
        let at = || {
            if self.path.is_empty() {
                "value".to_string()
            } else {
                self.path.join(".")
            }
        };
        if !v.is_finite() {
            Err(NotFinite(format!(
                "{} is {v}, but must be a finite number",
                at()
            )))
        } else if v.abs() > self.limit {
            Err(NotFinite(format!(
                "{} is {v:e}, beyond the bound ±{:e}",
                at(),
                self.limit
            )))
        } else {
            Ok(())
        }
    }
    fn nested<T: Serialize + ?Sized>(&mut self, name: String, v: &T) -> Result<(), NotFinite> {
        self.path.push(name);
        let r = v.serialize(&mut *self);
        self.path.pop();
        r
    }
}

macro_rules! ok_scalars {
    ($($f:ident: $t:ty),*) => { $(fn $f(self, _v: $t) -> Result<(), NotFinite> { Ok(()) })* };
}

impl ser::Serializer for &mut Walker {
    type Ok = ();
    type Error = NotFinite;
    type SerializeSeq = Self;
    type SerializeTuple = Self;
    type SerializeTupleStruct = Self;
    type SerializeTupleVariant = Self;
    type SerializeMap = Self;
    type SerializeStruct = Self;
    type SerializeStructVariant = Self;

    ok_scalars!(serialize_bool: bool, serialize_i8: i8, serialize_i16: i16, serialize_i32: i32,
        serialize_i64: i64, serialize_u8: u8, serialize_u16: u16, serialize_u32: u32,
        serialize_u64: u64, serialize_char: char, serialize_str: &str, serialize_bytes: &[u8]);
    fn serialize_f32(self, v: f32) -> Result<(), NotFinite> {
        self.float(f64::from(v))
    }
    fn serialize_f64(self, v: f64) -> Result<(), NotFinite> {
        self.float(v)
    }
    fn serialize_none(self) -> Result<(), NotFinite> {
        Ok(())
    }
    fn serialize_some<T: Serialize + ?Sized>(self, v: &T) -> Result<(), NotFinite> {
        v.serialize(self)
    }
    fn serialize_unit(self) -> Result<(), NotFinite> {
        Ok(())
    }
    fn serialize_unit_struct(self, _: &'static str) -> Result<(), NotFinite> {
        Ok(())
    }
    fn serialize_unit_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
    ) -> Result<(), NotFinite> {
        Ok(())
    }
    fn serialize_newtype_struct<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        v: &T,
    ) -> Result<(), NotFinite> {
        v.serialize(self)
    }
    fn serialize_newtype_variant<T: Serialize + ?Sized>(
        self,
        _: &'static str,
        _: u32,
        variant: &'static str,
        v: &T,
    ) -> Result<(), NotFinite> {
        self.nested(variant.to_string(), v)
    }
    fn serialize_seq(self, _: Option<usize>) -> Result<Self, NotFinite> {
        Ok(self)
    }
    fn serialize_tuple(self, _: usize) -> Result<Self, NotFinite> {
        Ok(self)
    }
    fn serialize_tuple_struct(self, _: &'static str, _: usize) -> Result<Self, NotFinite> {
        Ok(self)
    }
    fn serialize_tuple_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self, NotFinite> {
        Ok(self)
    }
    fn serialize_map(self, _: Option<usize>) -> Result<Self, NotFinite> {
        Ok(self)
    }
    fn serialize_struct(self, _: &'static str, _: usize) -> Result<Self, NotFinite> {
        Ok(self)
    }
    fn serialize_struct_variant(
        self,
        _: &'static str,
        _: u32,
        _: &'static str,
        _: usize,
    ) -> Result<Self, NotFinite> {
        Ok(self)
    }
}

macro_rules! walk_elements {
    ($($tr:ident :: $f:ident),*) => {$(
        impl<'a> ser::$tr for &'a mut Walker {
            type Ok = ();
            type Error = NotFinite;
            fn $f<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), NotFinite> {
                v.serialize(&mut **self)
            }
            fn end(self) -> Result<(), NotFinite> {
                Ok(())
            }
        }
    )*};
}
walk_elements!(
    SerializeSeq::serialize_element,
    SerializeTuple::serialize_element,
    SerializeTupleStruct::serialize_field,
    SerializeTupleVariant::serialize_field
);

impl ser::SerializeMap for &mut Walker {
    type Ok = ();
    type Error = NotFinite;
    fn serialize_key<T: Serialize + ?Sized>(&mut self, _: &T) -> Result<(), NotFinite> {
        Ok(())
    }
    fn serialize_value<T: Serialize + ?Sized>(&mut self, v: &T) -> Result<(), NotFinite> {
        v.serialize(&mut **self)
    }
    fn end(self) -> Result<(), NotFinite> {
        Ok(())
    }
}

macro_rules! walk_fields {
    ($($tr:ident),*) => {$(
        impl<'a> ser::$tr for &'a mut Walker {
            type Ok = ();
            type Error = NotFinite;
            fn serialize_field<T: Serialize + ?Sized>(&mut self, key: &'static str, v: &T) -> Result<(), NotFinite> {
                self.nested(key.to_string(), v)
            }
            fn end(self) -> Result<(), NotFinite> {
                Ok(())
            }
        }
    )*};
}
walk_fields!(SerializeStruct, SerializeStructVariant);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trial::{SmokeOutcome, TrialOutcome};

    #[test]
    fn finds_nan_deep_inside() {
        let mut o = SmokeOutcome {
            shape: "box".into(),
            rest_position: [0.0, 0.0, 0.1],
            rest_rotation: [0.0, 0.0, 0.0, 1.0],
            settle_time_s: 1.0,
            contacts: 4,
            settled: true,
        };
        assert!(check(&TrialOutcome::Smoke(o.clone())).is_ok());
        o.rest_position[1] = f64::NAN;
        let err = check(&TrialOutcome::Smoke(o.clone()))
            .unwrap_err()
            .to_string();
        assert!(err.contains("smoke.rest_position is NaN"), "{err}");
        o.rest_position[1] = 0.0;
        o.settle_time_s = f64::INFINITY;
        assert!(check(&TrialOutcome::Smoke(o)).is_err());
    }
}
