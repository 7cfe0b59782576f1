//! Parameters: defaults, case templates and `--set` overrides resolved into
//! one flat table of `section.key` values.
//!
//! `templates/defaults.toml` lists every key the pipeline reads; a template
//! or an override naming any other key is an error that suggests the nearest
//! valid keys. Values are type-checked against the default (an integer is
//! accepted where a float is expected).

use crate::error::Error;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use toml::Value;

pub const DEFAULTS_TOML: &str = include_str!("../../templates/defaults.toml");

/// Templates shipped inside the binary: (name, TOML text).
pub const BUILTIN_TEMPLATES: &[(&str, &str)] = &[
    (
        "colon-healthy",
        include_str!("../../templates/colon-healthy.toml"),
    ),
    (
        "colon-patch",
        include_str!("../../templates/colon-patch.toml"),
    ),
    ("duodenum", include_str!("../../templates/duodenum.toml")),
    (
        "u-loop-contact",
        include_str!("../../templates/u-loop-contact.toml"),
    ),
    (
        "hernia-moderate",
        include_str!("../../templates/hernia-moderate.toml"),
    ),
    (
        "hernia-severe",
        include_str!("../../templates/hernia-severe.toml"),
    ),
    ("adhesion", include_str!("../../templates/adhesion.toml")),
    (
        "balloon-distension",
        include_str!("../../templates/balloon-distension.toml"),
    ),
];

/// A case template: a partial parameter table plus a name and description.
#[derive(Debug, Clone)]
pub struct Template {
    pub name: String,
    pub description: String,
    /// Where it came from: `builtin` or a file path.
    pub origin: String,
    /// The template describes a patient case: it has no built-in geometry
    /// and needs a surface file (`input = "required"` in `[template]`).
    pub needs_input: bool,
    pub values: BTreeMap<String, Value>,
}

/// The resolved parameters of a case.
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    pub values: BTreeMap<String, Value>,
}

fn flatten(
    origin: &str,
    table: &toml::Table,
    skip: &[&str],
) -> Result<BTreeMap<String, Value>, Error> {
    let mut out = BTreeMap::new();
    for (section, v) in table {
        if skip.contains(&section.as_str()) {
            continue;
        }
        let Value::Table(t) = v else {
            return Err(Error::input(format!(
                "{origin}: top-level key `{section}` must be a [section] of parameters"
            )));
        };
        for (k, v) in t {
            if let Value::Table(_) = v {
                return Err(Error::input(format!(
                    "{origin}: `{section}.{k}` is a table; parameters are `section.key = value`"
                )));
            }
            out.insert(format!("{section}.{k}"), v.clone());
        }
    }
    Ok(out)
}

/// The default table (every valid key).
pub fn defaults() -> BTreeMap<String, Value> {
    // The defaults are part of the binary and tested; a parse failure here
    // is a build defect, reported as an internal error on first use.
    let table: toml::Table = DEFAULTS_TOML.parse().unwrap_or_default();
    flatten("defaults.toml", &table, &[]).unwrap_or_default()
}

fn parse_template(origin: &str, text: &str) -> Result<Template, Error> {
    let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
        Error::input(format!("template `{origin}`: {}", e.message()))
    })?;
    let meta = table.get("template").and_then(|v| v.as_table());
    let name = meta
        .and_then(|m| m.get("name"))
        .and_then(|v| v.as_str())
        .unwrap_or(origin)
        .to_string();
    let description = meta
        .and_then(|m| m.get("description"))
        .and_then(|v| v.as_str())
        .unwrap_or("")
        .to_string();
    let needs_input =
        meta.and_then(|m| m.get("input")).and_then(|v| v.as_str()) == Some("required");
    let values = flatten(&format!("template `{origin}`"), &table, &["template"])?;
    let defaults = defaults();
    for (k, v) in &values {
        check_key(&defaults, k, &format!("template `{origin}`"))?;
        coerce(&defaults[k], v.clone(), k, &format!("template `{origin}`"))?;
    }
    Ok(Template {
        name,
        description,
        origin: origin.to_string(),
        needs_input,
        values,
    })
}

/// Find a template by built-in name or by path to a TOML file.
pub fn load_template(name_or_path: &str) -> Result<Template, Error> {
    if let Some((_, text)) = BUILTIN_TEMPLATES.iter().find(|(n, _)| *n == name_or_path) {
        let mut t = parse_template(name_or_path, text)?;
        t.origin = "builtin".into();
        return Ok(t);
    }
    let path = Path::new(name_or_path);
    if path.extension().is_some_and(|e| e == "toml") || path.exists() {
        let text = std::fs::read_to_string(path).map_err(|e| {
            Error::input(format!(
                "cannot read template file `{}`: {e}",
                path.display()
            ))
        })?;
        return parse_template(&path.display().to_string(), &text);
    }
    let names: Vec<&str> = BUILTIN_TEMPLATES.iter().map(|(n, _)| *n).collect();
    Err(Error::input(format!(
        "unknown template `{name_or_path}`{}; built-in templates: {} (or give a path to a .toml file)",
        suggest(name_or_path, names.iter().copied()),
        names.join(", ")
    )))
}

/// ", did you mean `x`?" when a candidate is close to `wrong`.
fn suggest<'a>(wrong: &str, candidates: impl Iterator<Item = &'a str>) -> String {
    let mut best: Vec<(f64, &str)> = candidates
        .map(|c| (strsim::jaro_winkler(wrong, c), c))
        .filter(|(s, _)| *s > 0.8)
        .collect();
    best.sort_by(|a, b| b.0.total_cmp(&a.0));
    match best.first() {
        Some((_, c)) => format!(" (did you mean `{c}`?)"),
        None => String::new(),
    }
}

fn check_key(defaults: &BTreeMap<String, Value>, key: &str, origin: &str) -> Result<(), Error> {
    if defaults.contains_key(key) {
        return Ok(());
    }
    let hint = suggest(key, defaults.keys().map(|k| k.as_str()));
    let section = key.split('.').next().unwrap_or("");
    let same: Vec<&str> = defaults
        .keys()
        .filter(|k| k.split('.').next() == Some(section))
        .map(|k| k.as_str())
        .collect();
    let listing = if same.is_empty() {
        let sections: std::collections::BTreeSet<&str> = defaults
            .keys()
            .filter_map(|k| k.split('.').next())
            .collect();
        format!(
            "no section `{section}`; sections: {}",
            sections.into_iter().collect::<Vec<_>>().join(", ")
        )
    } else {
        format!("valid keys in [{section}]: {}", same.join(", "))
    };
    Err(Error::input(format!(
        "{origin}: unknown parameter `{key}`{hint}; {listing}"
    )))
}

fn type_name(v: &Value) -> &'static str {
    match v {
        Value::String(_) => "a string",
        Value::Integer(_) => "an integer",
        Value::Float(_) => "a number",
        Value::Boolean(_) => "true or false",
        Value::Datetime(_) => "a date",
        Value::Array(_) => "an array",
        Value::Table(_) => "a table",
    }
}

/// Bring `v` to the type of `default` where that is lossless.
fn coerce(default: &Value, v: Value, key: &str, origin: &str) -> Result<Value, Error> {
    let ok = match (default, &v) {
        (Value::Float(_), Value::Integer(i)) => return Ok(Value::Float(*i as f64)),
        (Value::Float(_), Value::Float(f)) if !f.is_finite() => {
            return Err(Error::input(format!(
                "{origin}: `{key}` must be a finite number, got {f}"
            )))
        }
        (Value::String(_), Value::String(_)) => true,
        (Value::String(_), Value::Array(_)) => true, // e.g. a point given instead of a name
        (Value::Integer(_), Value::Integer(_)) => true,
        (Value::Float(_), Value::Float(_)) => true,
        (Value::Boolean(_), Value::Boolean(_)) => true,
        (Value::Array(_), Value::Array(_)) => true,
        _ => false,
    };
    if ok {
        Ok(v)
    } else {
        Err(Error::input(format!(
            "{origin}: `{key}` expects {}, got {} ({v})",
            type_name(default),
            type_name(&v)
        )))
    }
}

/// Parse one `--set key=value` argument. The value is TOML (`20`, `0.5`,
/// `true`, `"text"`, `[1, 2, 3]`); a bare word is taken as a string.
pub fn parse_set(arg: &str) -> Result<(String, Value), Error> {
    let Some((k, v)) = arg.split_once('=') else {
        return Err(Error::input(format!(
            "--set `{arg}`: expected `section.key=value`, e.g. `repair.smooth_iterations=20`"
        )));
    };
    let k = k.trim().to_string();
    let v = v.trim();
    let parsed = format!("x = {v}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|t| t.get("x").cloned())
        .unwrap_or_else(|| Value::String(v.to_string()));
    Ok((k, parsed))
}

impl Params {
    /// Defaults, then the template, then the overrides in order.
    pub fn resolve(
        template: Option<&Template>,
        overrides: &[(String, Value)],
    ) -> Result<Params, Error> {
        let mut values = defaults();
        if values.is_empty() {
            return Err(Error::internal("the built-in defaults.toml does not parse"));
        }
        if let Some(t) = template {
            for (k, v) in &t.values {
                let v = coerce(&values[k], v.clone(), k, &format!("template `{}`", t.name))?;
                values.insert(k.clone(), v);
            }
        }
        for (k, v) in overrides {
            let defaults = defaults();
            check_key(&defaults, k, "--set")?;
            let v = coerce(&defaults[k], v.clone(), k, "--set")?;
            values.insert(k.clone(), v);
        }
        Ok(Params { values })
    }

    /// All parameters of one section, as `key → value` with the section
    /// prefix kept (what a stage's cache key hashes).
    pub fn section(&self, section: &str) -> BTreeMap<String, Value> {
        let prefix = format!("{section}.");
        self.values
            .iter()
            .filter(|(k, _)| k.starts_with(&prefix))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect()
    }

    fn get(&self, key: &str) -> Result<&Value, Error> {
        self.values.get(key).ok_or_else(|| {
            Error::internal(format!(
                "parameter `{key}` is read but not defined in defaults.toml"
            ))
        })
    }

    pub fn f64(&self, key: &str) -> Result<f64, Error> {
        match self.get(key)? {
            Value::Float(f) => Ok(*f),
            Value::Integer(i) => Ok(*i as f64),
            v => Err(Error::input(format!("`{key}` expects a number, got {v}"))),
        }
    }

    pub fn usize(&self, key: &str) -> Result<usize, Error> {
        match self.get(key)? {
            Value::Integer(i) if *i >= 0 => Ok(*i as usize),
            v => Err(Error::input(format!(
                "`{key}` expects a non-negative integer, got {v}"
            ))),
        }
    }

    pub fn u64(&self, key: &str) -> Result<u64, Error> {
        self.usize(key).map(|v| v as u64)
    }

    pub fn bool(&self, key: &str) -> Result<bool, Error> {
        match self.get(key)? {
            Value::Boolean(b) => Ok(*b),
            v => Err(Error::input(format!(
                "`{key}` expects true or false, got {v}"
            ))),
        }
    }

    pub fn str(&self, key: &str) -> Result<&str, Error> {
        match self.get(key)? {
            Value::String(s) => Ok(s),
            v => Err(Error::input(format!("`{key}` expects a string, got {v}"))),
        }
    }

    /// The resolved table as TOML text, sections in order.
    pub fn to_toml(&self) -> String {
        let mut root = toml::Table::new();
        for (k, v) in &self.values {
            if let Some((s, key)) = k.split_once('.') {
                let entry = root
                    .entry(s.to_string())
                    .or_insert_with(|| Value::Table(toml::Table::new()));
                if let Value::Table(t) = entry {
                    t.insert(key.to_string(), v.clone());
                }
            }
        }
        toml::to_string(&root).unwrap_or_default()
    }
}

/// Path of a template file if `name_or_path` names one on disk.
pub fn template_path(name_or_path: &str) -> Option<PathBuf> {
    let p = PathBuf::from(name_or_path);
    p.exists().then_some(p)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_parse_and_builtin_templates_resolve() {
        assert!(defaults().contains_key("repair.smooth_iterations"));
        for (name, _) in BUILTIN_TEMPLATES {
            let t = load_template(name).unwrap();
            Params::resolve(Some(&t), &[]).unwrap();
        }
    }

    #[test]
    fn overrides_are_typed_and_checked() {
        let (k, v) = parse_set("repair.smooth_iterations=20").unwrap();
        let p = Params::resolve(None, &[(k, v)]).unwrap();
        assert_eq!(p.usize("repair.smooth_iterations").unwrap(), 20);
        let p = Params::resolve(None, &[parse_set("repair.smooth_lambda=1").unwrap()]).unwrap();
        assert_eq!(p.f64("repair.smooth_lambda").unwrap(), 1.0);
        let p = Params::resolve(None, &[parse_set("ingest.units=mm").unwrap()]).unwrap();
        assert_eq!(p.str("ingest.units").unwrap(), "mm");
        let e = Params::resolve(None, &[parse_set("repair.smooth_iteration=20").unwrap()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("did you mean `repair.smooth_iterations`"), "{e}");
        assert!(e.contains("valid keys in [repair]"), "{e}");
        let e = Params::resolve(None, &[parse_set("repair.fill_holes=3").unwrap()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("expects true or false"), "{e}");
        let e = Params::resolve(None, &[parse_set("nosuch.key=3").unwrap()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("no section `nosuch`"), "{e}");
    }

    #[test]
    fn unknown_template_suggests() {
        let e = load_template("colon-healthi").unwrap_err().to_string();
        assert!(e.contains("did you mean `colon-healthy`"), "{e}");
    }
}
