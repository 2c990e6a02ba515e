//! One JSON object of a CIS 565 scene read key by key: a key that is absent
//! is reported as missing, one of the wrong type as malformed (with what it
//! holds), aliases as one key, and every key nobody read becomes a warning
//! naming it.

use crate::scene::{Warning, WarningKind};
use anyhow::{Context, Result, bail};
use glam::DVec3;
use serde_json::{Map, Value};
use std::collections::BTreeSet;

pub struct Section<'a> {
    /// Where the object is, for messages (`Camera`, `Objects[2]`).
    pub at: String,
    map: &'a Map<String, Value>,
    read: BTreeSet<&'a str>,
}

impl<'a> Section<'a> {
    pub fn new(at: impl Into<String>, value: &'a Value) -> Result<Self> {
        let at = at.into();
        let map = value
            .as_object()
            .with_context(|| format!("{at}: expected an object, got {}", kind(value)))?;
        Ok(Section {
            at,
            map,
            read: BTreeSet::new(),
        })
    }

    pub fn key(&self, key: &str) -> String {
        if self.at.is_empty() {
            key.to_owned()
        } else {
            format!("{}.{key}", self.at)
        }
    }

    /// The value of the first of `aliases` present; an error when several are.
    pub fn get_any(&mut self, aliases: &[&str]) -> Result<Option<(&'a str, &'a Value)>> {
        let present: Vec<(&'a str, &'a Value)> = aliases
            .iter()
            .filter_map(|k| self.map.get_key_value(*k))
            .map(|(k, v)| (k.as_str(), v))
            .collect();
        self.read.extend(present.iter().map(|(k, _)| *k));
        match present.as_slice() {
            [] => Ok(None),
            [one] => Ok(Some(*one)),
            many => {
                let names: Vec<String> = many.iter().map(|(k, _)| self.key(k)).collect();
                bail!(
                    "{} all say the same thing: give one of them",
                    names.join(" and ")
                )
            }
        }
    }

    pub fn get(&mut self, key: &str) -> Option<&'a Value> {
        let (k, v) = self.map.get_key_value(key)?;
        self.read.insert(k.as_str());
        Some(v)
    }

    fn required(&mut self, aliases: &[&str], what: &str) -> Result<(&'a str, &'a Value)> {
        self.get_any(aliases)?.with_context(|| {
            let names: Vec<String> = aliases.iter().map(|k| self.key(k)).collect();
            format!("{}: missing (expected {what})", names.join(" or "))
        })
    }

    pub fn string(&mut self, key: &str) -> Result<&'a str> {
        let (k, v) = self.required(&[key], "a string")?;
        v.as_str()
            .with_context(|| format!("{}: expected a string, got {}", self.key(k), kind(v)))
    }

    pub fn optional_string(&mut self, aliases: &[&str]) -> Result<Option<&'a str>> {
        match self.get_any(aliases)? {
            None => Ok(None),
            Some((k, v)) => v
                .as_str()
                .map(Some)
                .with_context(|| format!("{}: expected a string, got {}", self.key(k), kind(v))),
        }
    }

    /// The string and the full name of the alias that gave it (for messages).
    pub fn optional_named_string(&mut self, aliases: &[&str]) -> Result<Option<(String, &'a str)>> {
        let named = self.get_any(aliases)?.map(|(k, _)| self.key(k));
        Ok(named.zip(self.optional_string(aliases)?))
    }

    /// A key caustic renders without (motion blur's frames): read, with a
    /// warning saying what renders instead.
    pub fn approximate(&mut self, key: &str, how: &str, warnings: &mut Vec<Warning>) {
        if self.get(key).is_some() {
            warnings.push(Warning::new(
                WarningKind::Approximated,
                format!("{}: {how}", self.key(key)),
            ));
        }
    }

    pub fn number(&mut self, aliases: &[&str]) -> Result<f64> {
        let (k, v) = self.required(aliases, "a number")?;
        self.as_number(k, v)
    }

    pub fn optional_number(&mut self, aliases: &[&str]) -> Result<Option<f64>> {
        Ok(self.optional_named_number(aliases)?.map(|(_, x)| x))
    }

    /// The number and the full name of the alias that gave it (for messages).
    pub fn optional_named_number(&mut self, aliases: &[&str]) -> Result<Option<(String, f64)>> {
        match self.get_any(aliases)? {
            None => Ok(None),
            Some((k, v)) => Ok(Some((self.key(k), self.as_number(k, v)?))),
        }
    }

    pub fn named_number(&mut self, aliases: &[&str]) -> Result<(String, f64)> {
        let (k, v) = self.required(aliases, "a number")?;
        Ok((self.key(k), self.as_number(k, v)?))
    }

    fn as_number(&self, key: &str, v: &Value) -> Result<f64> {
        match v.as_f64() {
            Some(x) if x.is_finite() => Ok(x),
            _ => bail!(
                "{}: expected a finite number, got {}",
                self.key(key),
                kind(v)
            ),
        }
    }

    pub fn optional_int(&mut self, key: &str) -> Result<Option<u32>> {
        match self.get(key) {
            None => Ok(None),
            Some(v) => v
                .as_u64()
                .and_then(|x| u32::try_from(x).ok())
                .map(Some)
                .with_context(|| {
                    format!(
                        "{}: expected a non-negative integer, got {}",
                        self.key(key),
                        kind(v)
                    )
                }),
        }
    }

    pub fn ints<const N: usize>(&mut self, key: &str) -> Result<[u32; N]> {
        let what = format!("{N} non-negative integers");
        let (k, v) = self.required(&[key], &what)?;
        let err = || format!("{}: expected {what}, got {}", self.key(k), kind(v));
        let a = v.as_array().with_context(err)?;
        if a.len() != N {
            bail!(err());
        }
        let mut out = [0u32; N];
        for (o, x) in out.iter_mut().zip(a) {
            *o = x
                .as_u64()
                .and_then(|x| u32::try_from(x).ok())
                .with_context(err)?;
        }
        Ok(out)
    }

    pub fn vec3(&mut self, aliases: &[&str]) -> Result<DVec3> {
        let (k, v) = self.required(aliases, "3 finite numbers")?;
        self.as_vec3(k, v)
    }

    pub fn optional_vec3(&mut self, aliases: &[&str]) -> Result<Option<DVec3>> {
        match self.get_any(aliases)? {
            None => Ok(None),
            Some((k, v)) => self.as_vec3(k, v).map(Some),
        }
    }

    fn as_vec3(&self, key: &str, v: &Value) -> Result<DVec3> {
        let err = || {
            format!(
                "{}: expected 3 finite numbers, got {}",
                self.key(key),
                kind(v)
            )
        };
        let a = v.as_array().with_context(err)?;
        let x: Vec<f64> = a.iter().filter_map(Value::as_f64).collect();
        if a.len() != 3 || x.len() != 3 || x.iter().any(|c| !c.is_finite()) {
            bail!(err());
        }
        Ok(DVec3::new(x[0], x[1], x[2]))
    }

    /// Marks `key` as read, with a warning of its own (`why` it is not used).
    pub fn note_unused(&mut self, key: &str, why: &str, warnings: &mut Vec<Warning>) {
        if self.get(key).is_some() {
            warnings.push(Warning::new(
                WarningKind::UnusedKey,
                format!("{}: {why}", self.key(key)),
            ));
        }
    }

    /// A warning for every key nobody read.
    pub fn finish(self, warnings: &mut Vec<Warning>) {
        for key in self.map.keys() {
            if !self.read.contains(key.as_str()) {
                warnings.push(Warning::new(
                    WarningKind::UnusedKey,
                    format!("{}: not a key caustic reads, ignored", self.key(key)),
                ));
            }
        }
    }
}

/// What a JSON value is, for messages.
pub fn kind(v: &Value) -> String {
    match v {
        Value::Null => "null".into(),
        Value::Bool(b) => format!("{b}"),
        Value::Number(n) => format!("{n}"),
        Value::String(s) if s.len() <= 40 => format!("\"{s}\""),
        Value::String(_) => "a string".into(),
        Value::Array(a) => format!("an array of {}", a.len()),
        Value::Object(_) => "an object".into(),
    }
}
