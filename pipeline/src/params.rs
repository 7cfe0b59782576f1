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
    /// The flat `section.key → value` map (what the cache hashes).
    pub values: BTreeMap<String, Value>,
    /// The same values as typed sections (what the stage adapters read).
    pub typed: crate::sections::Sections,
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

/// What a parameter's value must be, checked when the table is resolved:
/// before any stage runs, so a bad value costs nothing upstream.
#[derive(Debug, Clone, Copy)]
enum Rule {
    /// A number > 0.
    Pos,
    /// A number >= 0.
    NonNeg,
    /// A number in [lo, hi].
    In(f64, f64),
    /// 0 (automatic) or a number in [lo, hi].
    AutoOrIn(f64, f64),
    /// A number in (lo, hi].
    Above(f64, f64),
    /// An integer >= this.
    IntAtLeast(i64),
    /// An integer in [lo, hi].
    IntIn(i64, i64),
    /// One of these words.
    OneOf(&'static [&'static str]),
    /// [x, y, z], finite, not zero.
    Direction,
    /// A word of `OneOf` or a point [x, y, z].
    WordOrPoint(&'static [&'static str]),
    /// A list of [x, y, z, nx, ny, nz] with a non-zero normal.
    Planes,
    /// A list of [from, to] ranges with from < to.
    Ranges,
    /// Any finite number (checked on reading).
    Any,
    /// A name: text on one line, at most 200 characters ("" for none).
    Name,
}

const PROXIMAL: &[&str] = &["auto", "min-x", "max-x", "min-y", "max-y", "min-z", "max-z"];

/// The rule of `key` (every key of defaults.toml has one; a test checks).
fn rule(key: &str) -> Option<Rule> {
    use Rule::*;
    let (section, name) = key.split_once('.')?;
    let material = ["material", "pre_strangulation", "strangulation", "adhesion"];
    if material.contains(&section) || section == "patch" {
        if name.ends_with("_scale") {
            return Some(NonNeg);
        }
        if name == "mu" {
            return Some(Pos);
        }
        if name.starts_with("k1_") || name.starts_with("k2_") {
            return Some(NonNeg);
        }
    }
    Some(match key {
        "geometry.sample" => OneOf(gut_mesh::samples::Shape::NAMES),
        "geometry.radius"
        | "geometry.length"
        | "geometry.bend_radius"
        | "geometry.pitch"
        | "geometry.turns"
        | "geometry.edge"
        | "geometry.gap" => Pos,
        "geometry.angle_deg" => Above(0.0, 360.0),
        "geometry.noise" => NonNeg,
        "geometry.seed" => IntAtLeast(0),
        "geometry.capped" => return None,
        "ingest.units" => OneOf(stages::ingest::UnitsChoice::NAMES),
        "ingest.part" => Name,
        "repair.weld_tolerance" | "repair.target_edge_length" => NonNeg,
        "repair.min_kept_area" => In(0.0, 1.0),
        "repair.max_hole_edges" => IntAtLeast(3),
        "repair.opening_fraction" | "open.opening_fraction" => Above(0.0, 10.0),
        "repair.smooth_iterations" | "repair.remesh_iterations" => IntIn(0, 10_000),
        "repair.smooth_lambda" => Above(0.0, 1.0),
        "repair.smooth_mu" => In(-1.0, 0.0),
        "repair.feature_angle" => Above(0.0, 180.0),
        "open.proximal" => WordOrPoint(PROXIMAL),
        "open.cut_depth" => Pos,
        "open.cut_planes" => Planes,
        "open.double_wall" => OneOf(stages::open::DoubleWallPolicy::NAMES),
        "open.cap_rule" => OneOf(stages::open::CapRule::NAMES),
        "open.min_kept_area" => In(0.0, 1.0),
        "open.min_kept_length" => In(0.0, 1.0),
        "bundle.heavy_data" => OneOf(crate::sections::HeavyData::NAMES),
        // a tenth of a millimetre to 5 cm: gut walls are 0.1–1 cm thick
        "thicken.thickness" => AutoOrIn(0.01, 5.0),
        "thicken.direction" => OneOf(stages::thicken::build::DirectionChoice::NAMES),
        "thicken.method" => OneOf(stages::thicken::build::Method::NAMES),
        "thicken.grid" => NonNeg,
        "thicken.normal_smoothing" => IntIn(0, 1000),
        "thicken.gap_fraction" => Above(0.0, 1.0),
        "thicken.min_fraction" => In(0.0, 1.0),
        "volume.mesher" => OneOf(crate::sections::Mesher::NAMES),
        "volume.layers" => IntIn(0, 50),
        "volume.max_aspect" => In(0.0, 100.0),
        "volume.algorithm" => OneOf(crate::sections::Algorithm3d::NAMES),
        "volume.threads" => IntIn(1, 1024),
        "volume.optimize_threshold" => In(0.0, 1.0),
        "volume.size_factor" => Above(0.0, 100.0),
        "volume.max_size" => NonNeg,
        "volume.min_radius_ratio" => In(0.0, 1.0),
        // from 10 µm to 2 cm; the stage also wants ten points along the tube
        "centreline.spacing" => In(0.001, 2.0),
        "centreline.smoothing" => IntIn(0, 10_000),
        "centreline.zeta" => OneOf(crate::sections::ZetaFrom::NAMES),
        "coordinates.theta_zero" => Direction,
        "probes.n" => IntIn(0, 10_000),
        "probes.ds" => Pos,
        "probes.s0" => NonNeg,
        "probes.theta" | "patch.theta" | "adhesion.theta" | "mesentery.theta0"
        | "mesentery.beta" | "mesentery.gamma" | "patch.s" => Any,
        // ε_i(s) > 0 everywhere: a rate, positive in the model
        "excitability.base" => Above(0.0, 1.0),
        "excitability.amplitude" => In(0.0, 1.0),
        // kPa: luminal pressures measured in the gut stay below about 27 kPa
        // (200 mmHg); a negative one would collapse the lumen, which needs
        // contact
        "lumen.pressure" => In(0.0, LUMEN_PRESSURE_MAX),
        // the Aliev model's thresholds and rest offsets, in its units
        "ep.a_s" | "ep.a_i" => In(0.0, 1.0),
        "ep.beta_s" | "ep.beta_i" => In(-1.0, 1.0),
        "ep.alpha_s" | "ep.alpha_i" => In(-10.0, 10.0),
        "fibres.angle" => In(0.0, 90.0),
        "excitability.length" => Pos,
        "mesentery.eta_max" | "mesentery.eta_min" => NonNeg,
        "mesentery.sigma" => Pos,
        "contact.max_gap" => NonNeg,
        // up to ten times Table 1's values: beyond them the model is not a
        // gut's slow wave
        "ep.k_s" | "ep.k_i" | "ep.lambda_s" | "ep.lambda_i" => Above(0.0, 100.0),
        "ep.epsilon_s" => Above(0.0, 1.0),
        // cm²/s
        "ep.d_si" | "ep.d_is" | "ep.d_s" | "ep.d_i" => In(0.0, 10.0),
        "activation.alpha_c" | "activation.alpha_l" => In(0.0, 1.0),
        "activation.beta_1" | "activation.beta_2" => Pos,
        "activation.v_th" => In(0.0, 1.0),
        "patch.r_max" => NonNeg,
        "patch.r_min" | "patch.depth" => Pos,
        "pre_strangulation.s" | "strangulation.s" | "adhesion.s" => Ranges,
        "adhesion.half_width" => Above(0.0, std::f64::consts::PI),
        "adhesion.eta_a" => NonNeg,
        "balloon.enabled" => return None,
        "balloon.position" => In(0.0, 1.0),
        "balloon.length" | "balloon.thickness" | "balloon.edge" => Pos,
        "balloon.radius_fraction" => Above(0.0, 1.0),
        "balloon.pressure" | "balloon.ramp" => NonNeg,
        _ => return None,
    })
}

/// The largest luminal pressure accepted, kPa (`lumen.pressure`, and the
/// solver's `--pressure`): well above any pressure measured in the gut.
pub const LUMEN_PRESSURE_MAX: f64 = 50.0;

/// The words `key` takes, when it takes one of a few (its rule's list, the
/// choice's `NAMES`); None for any other key.
pub fn words(key: &str) -> Option<&'static [&'static str]> {
    match rule(key)? {
        Rule::OneOf(w) | Rule::WordOrPoint(w) => Some(w),
        _ => None,
    }
}

/// What is wrong with `v` as the value of `key` by the rule `make` checks it
/// with, for the solver's own overrides (`solve --set ep.k=…`,
/// `--pressure`); `None` when it obeys it (or the key has no rule).
pub fn problem(key: &str, v: &Value) -> Option<String> {
    rule(key).and_then(|r| violates(r, v))
}

#[cfg(test)]
impl Rule {
    /// The range of a bounded rule as defaults.toml's comments write it:
    /// `[lo, hi]`, `(lo, hi]`, or `0 or [lo, hi]` (π as `π`).
    fn interval(self) -> Option<String> {
        let f = |x: f64| {
            if x == std::f64::consts::PI {
                "π".to_string()
            } else {
                format!("{x}")
            }
        };
        Some(match self {
            Rule::In(lo, hi) => format!("[{}, {}]", f(lo), f(hi)),
            Rule::Above(lo, hi) => format!("({}, {}]", f(lo), f(hi)),
            Rule::AutoOrIn(lo, hi) => format!("0 or [{}, {}]", f(lo), f(hi)),
            Rule::IntIn(lo, hi) => format!("[{lo}, {hi}]"),
            _ => return None,
        })
    }
}

fn number(v: &Value) -> Option<f64> {
    v.as_float()
        .or_else(|| v.as_integer().map(|i| i as f64))
        .filter(|x| x.is_finite())
}

fn numbers(v: &Value) -> Option<Vec<f64>> {
    v.as_array()?.iter().map(number).collect()
}

/// `None` when `v` obeys `rule`, else what it must be.
fn violates(rule: Rule, v: &Value) -> Option<String> {
    use Rule::*;
    let num = number(v);
    let fmt = |x: f64| format!("{x}");
    match rule {
        Pos => (!num.is_some_and(|x| x > 0.0)).then(|| "must be a number above 0".to_string()),
        NonNeg => (!num.is_some_and(|x| x >= 0.0)).then(|| "must be 0 or more".to_string()),
        In(lo, hi) => (!num.is_some_and(|x| x >= lo && x <= hi))
            .then(|| format!("must be between {} and {}", fmt(lo), fmt(hi))),
        AutoOrIn(lo, hi) => (!num.is_some_and(|x| x == 0.0 || (x >= lo && x <= hi))).then(|| {
            format!(
                "must be 0 (automatic) or between {} and {}",
                fmt(lo),
                fmt(hi)
            )
        }),
        Above(lo, hi) => (!num.is_some_and(|x| x > lo && x <= hi))
            .then(|| format!("must be above {} and at most {}", fmt(lo), fmt(hi))),
        IntAtLeast(lo) => (!v.as_integer().is_some_and(|i| i >= lo))
            .then(|| format!("must be an integer, at least {lo}")),
        IntIn(lo, hi) => (!v.as_integer().is_some_and(|i| i >= lo && i <= hi))
            .then(|| format!("must be an integer from {lo} to {hi}")),
        OneOf(words) => (!v.as_str().is_some_and(|s| words.contains(&s)))
            .then(|| format!("must be one of {}", words.join(", "))),
        Direction => (!numbers(v).is_some_and(|x| {
            x.len() == 3 && x.iter().all(|c| c.is_finite()) && x.iter().any(|&c| c != 0.0)
        }))
        .then(|| "must be a non-zero direction [x, y, z]".to_string()),
        WordOrPoint(words) => {
            let ok = match v {
                Value::String(s) => words.contains(&s.as_str()),
                _ => numbers(v).is_some_and(|x| x.len() == 3),
            };
            (!ok).then(|| {
                format!(
                    "must be one of {} or a point [x, y, z] in cm",
                    words.join(", ")
                )
            })
        }
        Planes => {
            let ok = v.as_array().is_some_and(|a| {
                a.iter().all(|p| {
                    numbers(p).is_some_and(|x| x.len() == 6 && x[3..].iter().any(|&c| c != 0.0))
                })
            });
            (!ok).then(|| {
                "must be a list of planes [x, y, z, nx, ny, nz]: a point in cm and a non-zero \
                 normal pointing at the part to remove"
                    .to_string()
            })
        }
        Ranges => {
            let range = |r: &Value| numbers(r).is_some_and(|x| x.len() == 2 && x[0] < x[1]);
            let ok = range(v) || v.as_array().is_some_and(|a| a.iter().all(range));
            (!ok).then(|| {
                "must be [from, to] or a list of [from, to] ranges of s in cm, from < to"
                    .to_string()
            })
        }
        Any => None,
        Name => (!v
            .as_str()
            .is_some_and(|s| s.chars().count() <= 200 && !s.chars().any(char::is_control)))
        .then(|| "must be a name: text on one line, at most 200 characters".to_string()),
    }
}

/// Check every value against its rule and the rules that tie keys
/// together; all problems in one message. `origin` says where a key's
/// value came from.
fn check_values(
    values: &BTreeMap<String, Value>,
    origin: &BTreeMap<String, String>,
) -> Result<(), Error> {
    let mut problems = Vec::new();
    let from = |k: &str| {
        origin
            .get(k)
            .map(|o| format!(" (from {o})"))
            .unwrap_or_default()
    };
    for (k, v) in values {
        if let Some(why) = rule(k).and_then(|r| violates(r, v)) {
            problems.push(format!("`{k}` = {v}{}: {why}", from(k)));
        }
    }
    let f = |k: &str| values.get(k).and_then(number);
    if let (Some(l), Some(m)) = (f("repair.smooth_lambda"), f("repair.smooth_mu")) {
        if m >= -l {
            problems.push(format!(
                "`repair.smooth_mu` = {m}{}: must be below -repair.smooth_lambda ({}), or smoothing shrinks the tube",
                from("repair.smooth_mu"),
                -l
            ));
        }
    }
    if let (Some(a), Some(b)) = (f("mesentery.eta_min"), f("mesentery.eta_max")) {
        if a > b {
            problems.push(format!(
                "`mesentery.eta_min` = {a}{}: must not exceed `mesentery.eta_max` ({b})",
                from("mesentery.eta_min")
            ));
        }
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(Error::input(problems.join("; ")))
    }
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
        let mut origin = BTreeMap::new();
        if let Some(t) = template {
            for (k, v) in &t.values {
                let v = coerce(&values[k], v.clone(), k, &format!("template `{}`", t.name))?;
                values.insert(k.clone(), v);
                origin.insert(k.clone(), format!("template `{}`", t.name));
            }
        }
        for (k, v) in overrides {
            let defaults = defaults();
            check_key(&defaults, k, "--set")?;
            let v = coerce(&defaults[k], v.clone(), k, "--set")?;
            values.insert(k.clone(), v);
            origin.insert(k.clone(), "--set".to_string());
        }
        check_values(&values, &origin)?;
        let typed = crate::sections::Sections::from_flat(&values)?;
        Ok(Params { values, typed })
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

    /// The comment that documents `key` in defaults.toml: the text after
    /// `#` on its own line and the comment lines right above it.
    fn comment_of(text: &str, section: &str, name: &str) -> Option<String> {
        let mut current = "";
        let mut above: Vec<&str> = Vec::new();
        for line in text.lines() {
            let t = line.trim();
            if let Some(s) = t.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
                current = s;
                above.clear();
                continue;
            }
            if let Some(c) = t.strip_prefix('#') {
                above.push(c);
                continue;
            }
            if t.is_empty() {
                above.clear();
                continue;
            }
            let key = t.split('=').next().unwrap_or("").trim();
            if current == section && key == name {
                let own = t.split_once('#').map(|(_, c)| c).unwrap_or("");
                return Some(format!("{} {own}", above.join(" ")));
            }
            above.clear();
        }
        None
    }

    /// Every bounded range that `make` checks is stated in defaults.toml,
    /// beside the key, as the check has it.
    #[test]
    fn every_checked_range_is_stated_in_defaults_toml() {
        let text = include_str!("../../templates/defaults.toml");
        let mut missing = Vec::new();
        for key in defaults().keys() {
            let Some(range) = rule(key).and_then(Rule::interval) else {
                continue;
            };
            let (section, name) = key.split_once('.').unwrap();
            let comment = comment_of(text, section, name).unwrap_or_default();
            if !comment.contains(&range) {
                missing.push(format!("{key}: {range}"));
            }
        }
        assert!(
            missing.is_empty(),
            "not stated in defaults.toml:\n{}",
            missing.join("\n")
        );
    }

    #[test]
    fn a_nan_or_infinite_value_is_named_as_such() {
        let e = Params::resolve(None, &[parse_set("ep.k_s=nan").unwrap()])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`ep.k_s` must be a finite number, got NaN"),
            "{e}"
        );
        let e = Params::resolve(None, &[parse_set("lumen.pressure=-inf").unwrap()])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`lumen.pressure` must be a finite number, got -inf"),
            "{e}"
        );
    }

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
        assert_eq!(p.typed.repair.smooth_iterations, 20);
        let p = Params::resolve(None, &[parse_set("repair.weld_tolerance=1").unwrap()]).unwrap();
        assert_eq!(p.typed.repair.weld_tolerance, 1.0);
        let p = Params::resolve(None, &[parse_set("ingest.units=mm").unwrap()]).unwrap();
        assert_eq!(p.typed.ingest.units, stages::ingest::UnitsChoice::Mm);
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
    fn every_parameter_has_a_rule_and_bad_values_are_refused_up_front() {
        for (k, v) in defaults() {
            let untyped = matches!(v, Value::Boolean(_));
            assert!(untyped || rule(&k).is_some(), "no rule for `{k}`");
        }
        let bad = [
            "contact.max_gap=-1",
            "thicken.thickness=1e-9",
            "ingest.part=\"two\\nlines\"",
            "thicken.thickness=10",
            "probes.n=-1",
            "coordinates.theta_zero=[0, 0, 0]",
            "coordinates.theta_zero=[inf, 0, 0]",
            "volume.threads=0",
            "open.cut_planes=[[0, 0, 0, 0, 0, 0]]",
            "strangulation.s=[[5, 2]]",
            "ingest.units=inch",
            "repair.smooth_mu=-0.2",
        ];
        for b in bad {
            let e = Params::resolve(None, &[parse_set(b).unwrap()])
                .unwrap_err()
                .to_string();
            let key = b.split('=').next().unwrap();
            assert!(e.contains(key) && e.contains("(from --set)"), "{b}: {e}");
        }
        let good = [
            "contact.max_gap=0",
            "thicken.thickness=0.3",
            "open.proximal=[1, 2, 3]",
            "open.cut_planes=[[0, 0, 0, 1, 0, 0]]",
            "strangulation.s=[[2, 5], [10, 12]]",
        ];
        for g in good {
            Params::resolve(None, &[parse_set(g).unwrap()]).unwrap();
        }
        // two problems at once are both named, on one line
        let e = Params::resolve(
            None,
            &[
                parse_set("probes.n=-1").unwrap(),
                parse_set("contact.max_gap=-1").unwrap(),
            ],
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("probes.n") && e.contains("contact.max_gap") && !e.contains('\n'),
            "{e}"
        );
    }

    #[test]
    fn unknown_template_suggests() {
        let e = load_template("colon-healthi").unwrap_err().to_string();
        assert!(e.contains("did you mean `colon-healthy`"), "{e}");
    }
}
