//! What a file was trained with, and what differs from what is asked.
//!
//! One typed record, [`TrainedWith`], says what a trained file was made
//! with: the trainer kind, the environment, the seed, the trainer's
//! settings (its serialised config, a JSON object) and, for a distilled
//! student, the teacher. A model file keeps it as JSON under the one
//! metadata key [`METADATA_KEY`] ([`crate::ModelMeta::trained_with`]), and
//! a checkpoint keeps its trainer's [`crate::Trainer::settings`]. One diff,
//! [`diff`] (on JSON, recursive on nested objects) and
//! [`TrainedWith::diff`] (on the record), lists what differs as
//! [`FieldDiff`]s: the reuse checks of model files and the
//! [`crate::Executor`]'s refusal to resume a checkpoint written with other
//! settings name the differing fields with it.
//!
//! Every field of the record is `#[serde(default)]`, and in the settings a
//! field absent on one side counts as the default's value: a file written
//! before a field existed compares equal to a config that leaves the new
//! field at its default.
//!
//! # Examples
//!
//! ```
//! use caaps_core::trained_with::{TrainedWith, diff};
//! use serde_json::json;
//! let on_file = TrainedWith {
//!     trainer: Some("ppo".into()),
//!     seed: Some(3),
//!     settings: json!({"learning_rate": 0.0003, "clip": {"eps": 0.2}}),
//!     ..TrainedWith::default()
//! };
//! let asked = TrainedWith {
//!     settings: json!({"learning_rate": 0.0003, "clip": {"eps": 0.1}}),
//!     ..on_file.clone()
//! };
//! let d = on_file.diff(&asked, &serde_json::Value::Null);
//! assert_eq!(d.len(), 1);
//! assert_eq!(d[0].to_string(), "clip.eps: 0.2 -> 0.1");
//! // A field the file does not record counts as the default's value.
//! let default = json!({"learning_rate": 0.0003, "gamma": 0.99});
//! let d = diff(&json!({"learning_rate": 0.0003}), &json!({"gamma": 0.9}), &default);
//! assert_eq!(d[0].to_string(), "gamma: 0.99 (not recorded: the default) -> 0.9");
//! ```

use serde::{Deserialize, Serialize};
use serde_json::Value;

/// The metadata key under which a model file keeps its [`TrainedWith`]
/// (as JSON).
pub const METADATA_KEY: &str = "trained_with";

/// The metadata keys in which files written before [`TrainedWith`] existed
/// recorded it; [`TrainedWith::from_legacy`] reads them.
pub const LEGACY_KEYS: [&str; 6] = [
    "trainer",
    "seed",
    "teacher",
    "ppo_config",
    "distill_config",
    "settings",
];

/// What a trained file was trained with.
///
/// Every field is optional (`#[serde(default)]`): what a file does not
/// record is not compared by [`TrainedWith::diff`], so files written before
/// a field existed are taken as they are.
///
/// # Examples
///
/// ```
/// use caaps_core::trained_with::TrainedWith;
/// let rec = TrainedWith::new("ppo")
///     .env("Pendulum-v1")
///     .seed(7)
///     .settings(&serde_json::json!({"updates": 10}));
/// let text = serde_json::to_string(&rec).unwrap();
/// assert_eq!(text, r#"{"trainer":"ppo","env_id":"Pendulum-v1","seed":7,"settings":{"updates":10}}"#);
/// // Fields a file lacks take their defaults.
/// let old: TrainedWith = serde_json::from_str(r#"{"trainer":"ppo"}"#).unwrap();
/// assert_eq!((old.trainer.as_deref(), old.seed), (Some("ppo"), None));
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrainedWith {
    /// The trainer kind (`"ppo"`, `"distill"`, `"cem"`, ...).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub trainer: Option<String>,
    /// The environment id it was trained on.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub env_id: Option<String>,
    /// The run seed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// For a distilled student: the teacher's name.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub teacher: Option<String>,
    /// The trainer's settings (its serialised config, a JSON object);
    /// `null` when not recorded.
    #[serde(skip_serializing_if = "Value::is_null")]
    pub settings: Value,
}

impl TrainedWith {
    /// A record of trainer `kind` and nothing else.
    pub fn new(kind: &str) -> Self {
        TrainedWith {
            trainer: Some(kind.to_string()),
            ..TrainedWith::default()
        }
    }

    /// With the environment id `env_id`.
    pub fn env(mut self, env_id: &str) -> Self {
        self.env_id = Some(env_id.to_string());
        self
    }

    /// With the run seed `seed`.
    pub fn seed(mut self, seed: u64) -> Self {
        self.seed = Some(seed);
        self
    }

    /// With the teacher `teacher`.
    pub fn teacher(mut self, teacher: &str) -> Self {
        self.teacher = Some(teacher.to_string());
        self
    }

    /// With `settings` serialised as the settings (`null` if it does not
    /// serialise).
    pub fn settings<T: Serialize + ?Sized>(mut self, settings: &T) -> Self {
        self.settings = serde_json::to_value(settings).unwrap_or(Value::Null);
        self
    }

    /// The record that a file written before [`TrainedWith`] existed kept
    /// in its metadata under [`LEGACY_KEYS`]: `trainer`, `seed`, `teacher`
    /// as strings, and the settings as JSON text under `ppo_config`,
    /// `distill_config` or `settings`; `env_id` is the file's own. `None`
    /// if no such key is present. A seed that is not an integer is not
    /// read (`get` still holds it).
    ///
    /// # Errors
    ///
    /// A message naming the key and the parser's error, for settings that
    /// are not JSON.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::trained_with::TrainedWith;
    /// let md = [("trainer", "ppo"), ("seed", "7"), ("ppo_config", r#"{"updates":3}"#)];
    /// let get = |k: &str| md.iter().find(|(key, _)| *key == k).map(|(_, v)| v.to_string());
    /// let rec = TrainedWith::from_legacy(get, Some("CartPole-v1")).unwrap().unwrap();
    /// assert_eq!(rec, TrainedWith::new("ppo").env("CartPole-v1").seed(7)
    ///     .settings(&serde_json::json!({"updates": 3})));
    /// assert_eq!(TrainedWith::from_legacy(|_| None, None), Ok(None));
    /// let bad = TrainedWith::from_legacy(|k| (k == "settings").then(|| "{".to_string()), None);
    /// assert!(bad.unwrap_err().starts_with("`settings` does not parse"));
    /// ```
    pub fn from_legacy(
        get: impl Fn(&str) -> Option<String>,
        env_id: Option<&str>,
    ) -> std::result::Result<Option<TrainedWith>, String> {
        if LEGACY_KEYS.iter().all(|k| get(k).is_none()) {
            return Ok(None);
        }
        let mut settings = Value::Null;
        for key in ["ppo_config", "distill_config", "settings"] {
            if let Some(text) = get(key) {
                settings = serde_json::from_str(&text)
                    .map_err(|e| format!("`{key}` does not parse: {e}"))?;
                break;
            }
        }
        Ok(Some(TrainedWith {
            trainer: get("trainer"),
            env_id: env_id.map(str::to_string),
            seed: get("seed").and_then(|s| s.parse().ok()),
            teacher: get("teacher"),
            settings,
        }))
    }

    /// What differs between this record (on file) and `asked`: each of
    /// `trainer`, `env_id`, `seed`, `teacher` and the settings that both
    /// record (a field one side leaves unset is not compared); the
    /// settings by [`diff`] with `default_settings` (the default config's
    /// settings, or `null` for none), their fields named by their own
    /// paths (`learning_rate`, `selector.hidden`). Empty when they agree.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::trained_with::TrainedWith;
    /// let file = TrainedWith::new("distill").seed(1).teacher("[64,64]");
    /// let asked = TrainedWith::new("distill").seed(2).teacher("[64,64]").env("Pendulum-v1");
    /// let d = file.diff(&asked, &serde_json::Value::Null);
    /// // the env is not on file: not compared
    /// assert_eq!(d.iter().map(|f| f.to_string()).collect::<Vec<_>>(), ["seed: 1 -> 2"]);
    /// ```
    pub fn diff(&self, asked: &TrainedWith, default_settings: &Value) -> Vec<FieldDiff> {
        let mut out = Vec::new();
        let text = |v: &Option<String>| v.clone().map(Value::String);
        for (field, have, want) in [
            ("trainer", text(&self.trainer), text(&asked.trainer)),
            ("env_id", text(&self.env_id), text(&asked.env_id)),
            (
                "seed",
                self.seed.map(Value::from),
                asked.seed.map(Value::from),
            ),
            ("teacher", text(&self.teacher), text(&asked.teacher)),
        ] {
            if let (Some(h), Some(w)) = (have, want)
                && h != w
            {
                out.push(FieldDiff {
                    field: field.to_string(),
                    on_file: Some(h),
                    recorded: true,
                    asked: Some(w),
                });
            }
        }
        if !self.settings.is_null() && !asked.settings.is_null() {
            out.extend(diff(&self.settings, &asked.settings, default_settings));
        }
        out
    }
}

/// One field that differs between what a file records and what is asked.
///
/// Displayed as `field: on_file -> asked` (strings without quotes, other
/// values as JSON), the value on file followed by `(not recorded: the
/// default)` when the file lacks the field, and `(unset)` for a side with
/// neither a value nor a default.
///
/// # Examples
///
/// ```
/// use caaps_core::trained_with::FieldDiff;
/// use serde_json::json;
/// let d = FieldDiff { field: "lr".into(), on_file: Some(json!(0.1)), recorded: true, asked: Some(json!(0.2)) };
/// assert_eq!(d.to_string(), "lr: 0.1 -> 0.2");
/// let d = FieldDiff { field: "env_id".into(), on_file: Some(json!("A")), recorded: true, asked: None };
/// assert_eq!(d.to_string(), "env_id: A -> (unset)");
/// let d = FieldDiff { recorded: false, asked: Some(json!("B")), ..d };
/// assert_eq!(d.to_string(), "env_id: A (not recorded: the default) -> B");
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FieldDiff {
    /// The dotted path of the field (`clip.eps`).
    pub field: String,
    /// Its value on file (or the default's, when not recorded); `None`
    /// when neither.
    pub on_file: Option<Value>,
    /// Whether the file records it (false: `on_file` is the default).
    pub recorded: bool,
    /// The value asked for; `None` when unset and without a default.
    pub asked: Option<Value>,
}

fn show(v: &Option<Value>) -> String {
    match v {
        None => "(unset)".to_string(),
        Some(Value::String(s)) => s.clone(),
        Some(v) => v.to_string(),
    }
}

impl std::fmt::Display for FieldDiff {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.field, show(&self.on_file))?;
        if !self.recorded && self.on_file.is_some() {
            write!(f, " (not recorded: the default)")?;
        }
        write!(f, " -> {}", show(&self.asked))
    }
}

/// The list `diffs` as one line, `a: 1 -> 2, b: x -> y` (for error
/// messages).
///
/// # Examples
///
/// ```
/// use caaps_core::trained_with::{diff, join};
/// let d = diff(&serde_json::json!({"a": 1, "b": 2}), &serde_json::json!({"a": 3, "b": 4}), &serde_json::Value::Null);
/// assert_eq!(join(&d), "a: 1 -> 3, b: 2 -> 4");
/// ```
pub fn join(diffs: &[FieldDiff]) -> String {
    diffs
        .iter()
        .map(|d| d.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

/// The fields in which `on_file` differs from `asked`, in field-path
/// order; nested objects are compared field by field (paths joined with
/// `.`), anything else (numbers, strings, lists) as a whole. A field
/// absent on one side takes its value in `default` (the same shape: the
/// default config's settings; `null` for no defaults), so that a file
/// older than a field compares equal when the field is asked at its
/// default.
///
/// # Examples
///
/// ```
/// use caaps_core::trained_with::diff;
/// use serde_json::json;
/// let file = json!({"net": {"hidden": [8], "gain": 1.0}, "kind": "cem"});
/// let asked = json!({"net": {"hidden": [16], "gain": 1.0}, "kind": "cem", "extra": true});
/// let d = diff(&file, &asked, &json!({"extra": true}));
/// assert_eq!(d.len(), 1); // `extra` is at its default
/// assert_eq!((d[0].field.as_str(), d[0].to_string()), ("net.hidden", "net.hidden: [8] -> [16]".into()));
/// assert!(diff(&file, &file, &serde_json::Value::Null).is_empty());
/// ```
pub fn diff(on_file: &Value, asked: &Value, default: &Value) -> Vec<FieldDiff> {
    let mut out = Vec::new();
    let default = (!default.is_null()).then_some(default);
    walk("", Some(on_file), Some(asked), default, &mut out);
    out
}

fn child<'a>(v: Option<&'a Value>, k: &str) -> Option<&'a Value> {
    v.and_then(Value::as_object)?.get(k)
}

fn walk(
    path: &str,
    have: Option<&Value>,
    want: Option<&Value>,
    default: Option<&Value>,
    out: &mut Vec<FieldDiff>,
) {
    let (h, w) = (have.or(default), want.or(default));
    if let (Some(Value::Object(ho)), Some(Value::Object(wo))) = (h, w) {
        let mut keys: Vec<&String> = ho.keys().chain(wo.keys()).collect();
        keys.sort();
        keys.dedup();
        for k in keys {
            let p = if path.is_empty() {
                k.clone()
            } else {
                format!("{path}.{k}")
            };
            walk(&p, child(have, k), child(want, k), child(default, k), out);
        }
    } else if h != w {
        out.push(FieldDiff {
            field: path.to_string(),
            on_file: h.cloned(),
            recorded: have.is_some(),
            asked: w.cloned(),
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn nested_fields_are_listed_by_path() {
        let file = json!({"a": {"b": {"c": 1, "d": 2}, "e": [1, 2]}, "f": "x"});
        let asked = json!({"a": {"b": {"c": 1, "d": 3}, "e": [1]}, "f": "y"});
        let d = diff(&file, &asked, &Value::Null);
        let fields: Vec<&str> = d.iter().map(|d| d.field.as_str()).collect();
        assert_eq!(fields, ["a.b.d", "a.e", "f"]);
        assert_eq!(join(&d), "a.b.d: 2 -> 3, a.e: [1,2] -> [1], f: x -> y");
    }

    #[test]
    fn a_field_absent_from_an_old_file_is_at_its_default() {
        let default = json!({"lr": 0.1, "clip": {"eps": 0.2, "new": false}});
        let old = json!({"lr": 0.1, "clip": {"eps": 0.2}});
        // the new nested field asked at its default: equal
        let asked = json!({"lr": 0.1, "clip": {"eps": 0.2, "new": false}});
        assert!(diff(&old, &asked, &default).is_empty());
        // asked otherwise: named, with the default shown as not recorded
        let asked = json!({"lr": 0.1, "clip": {"eps": 0.2, "new": true}});
        let d = diff(&old, &asked, &default);
        assert_eq!(
            join(&d),
            "clip.new: false (not recorded: the default) -> true"
        );
        assert!(!d[0].recorded);
        // without defaults an absent field differs from a present one
        let d = diff(&old, &asked, &Value::Null);
        assert_eq!(join(&d), "clip.new: (unset) -> true");
    }

    #[test]
    fn a_whole_object_absent_on_one_side_is_walked_through_its_default() {
        let default = json!({"eval": {"every": 0, "episodes": 5}});
        let d = diff(&json!({}), &json!({"eval": {"every": 3}}), &default);
        assert_eq!(join(&d), "eval.every: 0 (not recorded: the default) -> 3");
    }

    #[test]
    fn the_record_compares_what_both_sides_record() {
        let file = TrainedWith::new("ppo")
            .env("A")
            .seed(1)
            .settings(&json!({"x": 1}));
        assert!(file.diff(&file, &Value::Null).is_empty());
        let asked = TrainedWith::new("ppo")
            .env("B")
            .seed(2)
            .settings(&json!({"x": 2}));
        assert_eq!(
            join(&file.diff(&asked, &Value::Null)),
            "env_id: A -> B, seed: 1 -> 2, x: 1 -> 2"
        );
        // a file without settings or seed: only the env is compared
        let old = TrainedWith::new("ppo").env("A");
        assert_eq!(join(&old.diff(&asked, &Value::Null)), "env_id: A -> B");
    }
}
