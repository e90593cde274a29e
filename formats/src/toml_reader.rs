//! A strict reader over a parsed TOML document that remembers where every value came
//! from, so that each error names the file, the line and the dotted key.
//!
//! Each table is read through a [`TableReader`], which records the keys asked for;
//! [`TableReader::finish`] then rejects whatever key nobody asked for (pbrt-v4 style:
//! an unknown or misspelt parameter is an error, never silently ignored).

use glam::Vec3;
use std::cell::RefCell;
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use toml::Spanned;
use toml::de::{DeTable, DeValue};

/// An error in a description file: file, line, key and what is wrong.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub struct DescError {
    pub file: PathBuf,
    pub line: usize,
    /// Dotted key path (`materials.white.kind`); empty for syntax errors.
    pub key: String,
    pub message: String,
}

impl fmt::Display for DescError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.line == 0 && self.key.is_empty() {
            // About the whole file (it could not be read): no line to name.
            write!(f, "{}: {}", self.file.display(), self.message)
        } else if self.key.is_empty() {
            write!(f, "{}:{}: {}", self.file.display(), self.line, self.message)
        } else {
            write!(f, "{}:{}: `{}`: {}", self.file.display(), self.line, self.key, self.message)
        }
    }
}

impl DescError {
    /// An error about the whole file (line 0: it could not be read at all).
    pub fn file(path: &Path, message: impl Into<String>) -> Self {
        DescError { file: path.to_owned(), line: 0, key: String::new(), message: message.into() }
    }
}

/// Reads a description file as UTF-8 text.
pub fn read_text(path: &Path) -> Result<String, DescError> {
    let bytes = std::fs::read(path).map_err(|e| DescError::file(path, format!("cannot read: {e}")))?;
    String::from_utf8(bytes).map_err(|e| DescError::file(path, format!("not UTF-8: {e}")))
}

/// The source of one description file.
pub struct Doc<'s> {
    pub path: &'s Path,
    pub src: &'s str,
}

impl<'s> Doc<'s> {
    pub fn line_of(&self, offset: usize) -> usize {
        let end = offset.min(self.src.len());
        self.src.as_bytes()[..end].iter().filter(|&&b| b == b'\n').count() + 1
    }

    pub fn error(&self, span: Range<usize>, key: &str, message: impl Into<String>) -> DescError {
        DescError {
            file: self.path.to_owned(),
            line: self.line_of(span.start),
            key: key.to_owned(),
            message: message.into(),
        }
    }

    /// Parses the whole document as a table.
    pub fn parse(&self) -> Result<Spanned<DeTable<'s>>, DescError> {
        DeTable::parse(self.src).map_err(|e| {
            let span = e.span().unwrap_or(0..0);
            // The parser's message is multi-line with a source excerpt; keep its first line.
            let msg = e.message().lines().next().unwrap_or("invalid TOML").to_owned();
            self.error(span, "", format!("TOML syntax error: {msg}"))
        })
    }
}

/// Reads the keys of one table, tracking which were used.
pub struct TableReader<'d, 's> {
    doc: &'d Doc<'s>,
    prefix: String,
    table: &'d DeTable<'s>,
    span: Range<usize>,
    used: RefCell<Vec<String>>,
}

fn type_name(v: &DeValue<'_>) -> &'static str {
    match v {
        DeValue::String(_) => "a string",
        DeValue::Integer(_) => "an integer",
        DeValue::Float(_) => "a float",
        DeValue::Boolean(_) => "a boolean",
        DeValue::Datetime(_) => "a date",
        DeValue::Array(_) => "an array",
        DeValue::Table(_) => "a table",
    }
}

fn number(v: &DeValue<'_>) -> Option<f64> {
    match v {
        DeValue::Integer(i) => i64::from_str_radix(&i.as_str().replace('_', ""), i.radix()).ok().map(|x| x as f64),
        DeValue::Float(f) => f.as_str().replace('_', "").parse::<f64>().ok(),
        _ => None,
    }
}

impl<'d, 's> TableReader<'d, 's> {
    pub fn root(doc: &'d Doc<'s>, table: &'d Spanned<DeTable<'s>>) -> Self {
        TableReader {
            doc,
            prefix: String::new(),
            table: table.get_ref(),
            span: table.span(),
            used: RefCell::new(vec![]),
        }
    }

    fn child(&self, key: &str, table: &'d DeTable<'s>, span: Range<usize>) -> Self {
        TableReader { doc: self.doc, prefix: self.path_of(key), table, span, used: RefCell::new(vec![]) }
    }

    /// Dotted path of `key` in this table.
    pub fn path_of(&self, key: &str) -> String {
        if self.prefix.is_empty() { key.to_owned() } else { format!("{}.{key}", self.prefix) }
    }

    /// Line of the table itself (its header).
    pub fn line(&self) -> usize {
        self.doc.line_of(self.span.start)
    }

    fn lookup(&self, key: &str) -> Option<&'d Spanned<DeValue<'s>>> {
        let v = self.table.iter().find(|(k, _)| k.get_ref().as_ref() == key).map(|(_, v)| v);
        if v.is_some() {
            self.used.borrow_mut().push(key.to_owned());
        }
        v
    }

    /// An error at `key` (its value's line if present, else the table's).
    pub fn error(&self, key: &str, message: impl Into<String>) -> DescError {
        let span =
            self.table.iter().find(|(k, _)| k.get_ref().as_ref() == key).map_or(self.span.clone(), |(k, _)| k.span());
        self.doc.error(span, &self.path_of(key), message)
    }

    fn value_error(&self, key: &str, v: &Spanned<DeValue<'_>>, message: impl Into<String>) -> DescError {
        self.doc.error(v.span(), &self.path_of(key), message)
    }

    pub fn missing(&self, key: &str, what: &str) -> DescError {
        self.doc.error(self.span.clone(), &self.path_of(key), format!("missing; {what}"))
    }

    pub fn string(&self, key: &str) -> Result<Option<String>, DescError> {
        match self.lookup(key) {
            None => Ok(None),
            Some(v) => match v.get_ref() {
                DeValue::String(s) => Ok(Some(s.to_string())),
                other => Err(self.value_error(key, v, format!("expected a string, found {}", type_name(other)))),
            },
        }
    }

    pub fn bool(&self, key: &str) -> Result<Option<bool>, DescError> {
        match self.lookup(key) {
            None => Ok(None),
            Some(v) => match v.get_ref() {
                DeValue::Boolean(b) => Ok(Some(*b)),
                other => Err(self.value_error(key, v, format!("expected true or false, found {}", type_name(other)))),
            },
        }
    }

    /// A finite number within `range` (inclusive).
    pub fn f64_in(&self, key: &str, lo: f64, hi: f64) -> Result<Option<f64>, DescError> {
        let Some(v) = self.lookup(key) else {
            return Ok(None);
        };
        let Some(x) = number(v.get_ref()) else {
            return Err(self.value_error(key, v, format!("expected a number, found {}", type_name(v.get_ref()))));
        };
        if !(x.is_finite() && x >= lo && x <= hi) {
            return Err(self.value_error(key, v, format!("{x} is out of range [{lo}, {hi}]")));
        }
        Ok(Some(x))
    }

    pub fn f32_in(&self, key: &str, lo: f64, hi: f64) -> Result<Option<f32>, DescError> {
        Ok(self.f64_in(key, lo, hi)?.map(|x| x as f32))
    }

    /// A non-negative integer within `range`.
    pub fn u64_in(&self, key: &str, lo: u64, hi: u64) -> Result<Option<u64>, DescError> {
        let Some(v) = self.lookup(key) else {
            return Ok(None);
        };
        let parsed = match v.get_ref() {
            DeValue::Integer(i) => u64::from_str_radix(&i.as_str().replace('_', ""), i.radix()).ok(),
            other => {
                return Err(self.value_error(key, v, format!("expected an integer, found {}", type_name(other))));
            }
        };
        match parsed {
            Some(x) if x >= lo && x <= hi => Ok(Some(x)),
            _ => Err(self.value_error(key, v, format!("out of range [{lo}, {hi}]"))),
        }
    }

    /// An array of three finite numbers, each within `[lo, hi]`.
    pub fn vec3_in(&self, key: &str, lo: f64, hi: f64) -> Result<Option<Vec3>, DescError> {
        let Some(v) = self.lookup(key) else {
            return Ok(None);
        };
        let DeValue::Array(items) = v.get_ref() else {
            return Err(self.value_error(
                key,
                v,
                format!("expected an array of 3 numbers, found {}", type_name(v.get_ref())),
            ));
        };
        if items.len() != 3 {
            return Err(self.value_error(key, v, format!("expected 3 numbers, found {}", items.len())));
        }
        let mut out = [0.0f32; 3];
        for (o, item) in out.iter_mut().zip(items.iter()) {
            let Some(x) = number(item.get_ref()) else {
                return Err(self.value_error(
                    key,
                    item,
                    format!("expected a number, found {}", type_name(item.get_ref())),
                ));
            };
            if !(x.is_finite() && x >= lo && x <= hi) {
                return Err(self.value_error(key, item, format!("{x} is out of range [{lo}, {hi}]")));
            }
            *o = x as f32;
        }
        Ok(Some(Vec3::from_array(out)))
    }

    /// A number (applied to all three components) or an array of three, each in `[lo, hi]`.
    pub fn scalar_or_vec3_in(&self, key: &str, lo: f64, hi: f64) -> Result<Option<Vec3>, DescError> {
        let is_array = self
            .table
            .iter()
            .find(|(k, _)| k.get_ref().as_ref() == key)
            .is_some_and(|(_, v)| matches!(v.get_ref(), DeValue::Array(_)));
        if is_array { self.vec3_in(key, lo, hi) } else { Ok(self.f64_in(key, lo, hi)?.map(|x| Vec3::splat(x as f32))) }
    }

    /// A sub-table.
    pub fn table(&self, key: &str) -> Result<Option<TableReader<'d, 's>>, DescError> {
        match self.lookup(key) {
            None => Ok(None),
            Some(v) => match v.get_ref() {
                DeValue::Table(t) => Ok(Some(self.child(key, t, v.span()))),
                other => Err(self.value_error(key, v, format!("expected a table, found {}", type_name(other)))),
            },
        }
    }

    /// An array of tables (`[[key]]`); a single table is accepted as an array of one.
    pub fn tables(&self, key: &str) -> Result<Vec<TableReader<'d, 's>>, DescError> {
        let Some(v) = self.lookup(key) else {
            return Ok(vec![]);
        };
        match v.get_ref() {
            DeValue::Table(t) => Ok(vec![self.child(key, t, v.span())]),
            DeValue::Array(items) => items
                .iter()
                .enumerate()
                .map(|(i, item)| match item.get_ref() {
                    DeValue::Table(t) => Ok(self.child(&format!("{key}[{i}]"), t, item.span())),
                    other => Err(self.value_error(key, item, format!("expected a table, found {}", type_name(other)))),
                })
                .collect(),
            other => Err(self.value_error(key, v, format!("expected [[{key}]] tables, found {}", type_name(other)))),
        }
    }

    /// Every entry of this table as a sub-table (`[materials.NAME]`), in file order.
    pub fn named_tables(&self) -> Result<Vec<(String, TableReader<'d, 's>)>, DescError> {
        let mut entries: Vec<_> = self.table.iter().collect();
        entries.sort_by_key(|(k, _)| k.span().start);
        entries
            .into_iter()
            .map(|(k, v)| {
                let name = k.get_ref().to_string();
                self.used.borrow_mut().push(name.clone());
                match v.get_ref() {
                    DeValue::Table(t) => Ok((name.clone(), self.child(&name, t, v.span()))),
                    other => Err(self.value_error(&name, v, format!("expected a table, found {}", type_name(other)))),
                }
            })
            .collect()
    }

    /// Rejects the first key (in file order) that nobody read; `known` lists the valid
    /// keys for the message.
    pub fn finish(&self, known: &[&str]) -> Result<(), DescError> {
        let used = self.used.borrow();
        let mut unknown: Vec<_> =
            self.table.iter().filter(|(k, _)| !used.iter().any(|u| u == k.get_ref().as_ref())).collect();
        unknown.sort_by_key(|(k, _)| k.span().start);
        if let Some((k, _)) = unknown.first() {
            let name = k.get_ref().to_string();
            let hint = if known.is_empty() { String::new() } else { format!(" (known here: {})", known.join(", ")) };
            return Err(self.doc.error(k.span(), &self.path_of(&name), format!("unknown key{hint}")));
        }
        Ok(())
    }
}
