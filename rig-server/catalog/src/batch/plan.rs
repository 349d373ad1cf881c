//! Batch plans: controllers (with parameter sets, each on the plan's board or its own) ×
//! scenarios × seeds × repeats,
//! as TOML (`rig-server batch PLAN.toml`) or JSON (`POST /api/batches`), checked once and
//! expanded into [`Slot`]s, one per planned trial.

use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serialize};

use rig_core::config::{BoardSpec, FieldError, TrialConfig};

/// Most trials one plan may expand to (a typo in `seeds` should not queue a million).
pub const MAX_TRIALS: usize = 100_000;
/// Most `[[controllers]]` and `[[scenarios]]` entries of one plan, each.
pub const MAX_ENTRIES: usize = 256;

/// The longest plan name, in characters.
pub const MAX_NAME_CHARS: usize = 128;

/// Seeds of a plan: a count `N` (meaning `1..=N`) or an explicit list.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(untagged)]
pub enum Seeds {
    /// `1..=N`.
    Count(u64),
    /// These seeds, in this order.
    List(Vec<u64>),
}

impl Seeds {
    /// How many seeds, without listing them (a count may be anything a client sends).
    pub fn len(&self) -> u64 {
        match self {
            Self::Count(n) => *n,
            Self::List(v) => v.len() as u64,
        }
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The seeds in plan order. Call only on a checked plan: a count is listed in full.
    pub fn to_vec(&self) -> Vec<u64> {
        match self {
            Self::Count(n) => (1..=*n).collect(),
            Self::List(v) => v.clone(),
        }
    }
}

/// A batch plan as a user writes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    /// Name shown in the report and the dashboard.
    pub name: String,
    /// The board every trial flies against (default `in-process`), unless its controller entry
    /// names one of its own.
    #[serde(default = "default_board")]
    pub board: String,
    /// Seeds of sensor noise, turbulence and initial attitude.
    pub seeds: Seeds,
    /// Trials per (controller, scenario, seed); useful on boards that are not deterministic.
    #[serde(default = "one")]
    pub repeats: u32,
    /// Seed of the report's bootstrap resampling (each summary derives its own from it).
    #[serde(default = "one_u64")]
    pub batch_seed: u64,
    /// A trial configuration applied to every trial.
    #[serde(default)]
    pub base: TrialConfig,
    /// Controllers under test; each may carry its own parameters.
    pub controllers: Vec<Entry>,
    /// Scenarios; each may carry parameter overrides (the paper's δ differs per experiment).
    pub scenarios: Vec<Entry>,
    /// For a fleet (`--on-fleet`): the class of worker that flies every trial, a tag such as
    /// `bench` that workers claim with `--tags bench`; each flies it on its own `--board`.
    /// Without it a trial goes to the workers of its board. A single rig has no workers to
    /// choose from and refuses a plan that names one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub worker_class: Option<String>,
}

/// Longest worker class (and `--tags` entry).
pub const MAX_CLASS_LEN: usize = 64;

/// Why `class` cannot be a worker class or tag (1–64 of a–z, 0–9, `-`, `_`, `.`), if it cannot.
pub fn class_error(class: &str) -> Option<String> {
    let ok = !class.is_empty()
        && class.len() <= MAX_CLASS_LEN
        && class
            .bytes()
            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b"-_.".contains(&b));
    (!ok).then(|| {
        format!(
            "{class:?} is not a worker class: 1–{MAX_CLASS_LEN} characters of a–z, 0–9, '-', '_' \
             and '.' (a tag workers claim with --tags)"
        )
    })
}

fn default_board() -> String {
    "in-process".into()
}
fn one() -> u32 {
    1
}
fn one_u64() -> u64 {
    1
}

/// A `[[controllers]]` or `[[scenarios]]` entry: a label and the trial configuration it sets.
#[derive(Debug, Clone, Default, PartialEq, Serialize, utoipa::ToSchema)]
pub struct Entry {
    /// Label in the report (default: the controller or scenario name).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// What this entry sets.
    #[serde(flatten)]
    pub config: TrialConfig,
}

// By hand: `#[serde(flatten)]` would silently accept misspelt fields, and a batch that runs all
// night with `delat = 0.5` ignored is worse than one that refuses to start.
impl<'de> Deserialize<'de> for Entry {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let mut map = serde_json::Map::<String, serde_json::Value>::deserialize(d)?;
        let name = match map.remove("name") {
            None | Some(serde_json::Value::Null) => None,
            Some(serde_json::Value::String(s)) => Some(s),
            Some(other) => {
                return Err(D::Error::custom(format!(
                    "name must be a string, not {other}"
                )));
            }
        };
        let config =
            TrialConfig::deserialize(serde_json::Value::Object(map)).map_err(D::Error::custom)?;
        Ok(Self { name, config })
    }
}

/// One planned trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Slot {
    /// Position in the plan (0-based), the key of its attempts.
    pub index: u32,
    /// Controller label.
    pub controller: String,
    /// Scenario label.
    pub scenario: String,
    /// Seed.
    pub seed: u64,
    /// Repeat (0-based).
    pub repeat: u32,
    /// The full trial configuration.
    pub config: TrialConfig,
}

/// Every problem of a plan, each with the field it came from.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid batch plan: {}", rig_core::config::ConfigErrors(.0.clone()))]
pub struct PlanErrors(pub Vec<FieldError>);

impl Plan {
    /// Parse TOML.
    pub fn from_toml(text: &str) -> Result<Self, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }

    /// The built-in plan `paper`: Experiments 1 and 2 of the paper for the three controllers
    /// with `seeds` seeds of realistic sensor noise, in process at 1000 Hz.
    pub fn paper(seeds: u64) -> Self {
        let scenario = |name: &str, delta: f32| {
            let mut config = TrialConfig {
                scenario: Some(name.into()),
                ..TrialConfig::default()
            };
            config.clf.delta = Some(delta);
            Entry { name: None, config }
        };
        let controller = |name: &str| Entry {
            name: None,
            config: TrialConfig {
                controller: Some(name.into()),
                ..TrialConfig::default()
            },
        };
        Self {
            name: "paper".into(),
            board: "in-process".into(),
            seeds: Seeds::Count(seeds),
            repeats: 1,
            batch_seed: 1,
            base: TrialConfig {
                sensors: Some(rig_core::config::Sensors::Realistic),
                rate_hz: Some(1000.0),
                ..TrialConfig::default()
            },
            controllers: ["clf", "clf-no-attenuation", "pid"].map(controller).into(),
            // δ = 0.12 in Experiment 1, 0.5 in Experiment 2 (docs/controller.md §12).
            scenarios: vec![scenario("paper-exp1", 0.12), scenario("paper-exp2", 0.5)],
            worker_class: None,
        }
    }

    /// The board, checked.
    pub fn board_spec(&self) -> Result<BoardSpec, PlanErrors> {
        BoardSpec::parse(&self.board).map_err(|message| {
            PlanErrors(vec![FieldError {
                field: "board".into(),
                message,
            }])
        })
    }

    /// Every board the plan flies on, the plan's first, each once, checked.
    pub fn boards(&self) -> Result<Vec<BoardSpec>, PlanErrors> {
        let mut boards = vec![self.board_spec()?];
        for (i, c) in self.controllers.iter().enumerate() {
            let Some(b) = &c.config.board else { continue };
            let spec = BoardSpec::parse(b).map_err(|message| {
                PlanErrors(vec![FieldError {
                    field: format!("controllers[{i}].board"),
                    message,
                }])
            })?;
            if !boards.contains(&spec) {
                boards.push(spec);
            }
        }
        Ok(boards)
    }

    /// Controller labels in plan order.
    pub fn controller_labels(&self) -> Vec<String> {
        self.controllers
            .iter()
            .map(|c| label(c, c.config.controller.as_deref(), "controller", 0))
            .collect()
    }

    /// Scenario labels in plan order.
    pub fn scenario_labels(&self) -> Vec<String> {
        self.scenarios
            .iter()
            .enumerate()
            .map(|(i, s)| label(s, s.config.scenario.as_deref(), "schedule", i))
            .collect()
    }

    /// Check the plan and expand it into one slot per trial.
    ///
    /// Order is seed-major (repeat, seed, scenario, controller), so a batch stopped halfway has
    /// every controller at the same seeds rather than some controllers finished and others not.
    pub fn expand(&self) -> Result<Vec<Slot>, PlanErrors> {
        // The size first, in checked arithmetic, before anything is listed: a count of 2^40
        // seeds must be an error, not an allocation; nor may the entries be so many that
        // checking them takes the server's time.
        let mut errs = Vec::new();
        let total = self.check_size(&mut errs)?;
        let seeds = self.seeds.to_vec();
        self.check_top(&mut errs, &seeds);
        self.check_entries(&mut errs);
        let c_labels = self.controller_labels();
        let s_labels = self.scenario_labels();
        for (what, labels) in [("controllers", &c_labels), ("scenarios", &s_labels)] {
            for (i, l) in labels.iter().enumerate() {
                if labels[..i].contains(l) {
                    let message = format!("label {l:?} is used twice; give each entry a name");
                    bad(&mut errs, format!("{what}[{i}].name"), message);
                }
            }
        }
        if !errs.is_empty() {
            return Err(PlanErrors(errs));
        }
        let combined = self.combine(seeds.first().copied())?;
        let mut slots = Vec::with_capacity(usize::try_from(total).unwrap_or(0));
        for repeat in 0..self.repeats {
            for &seed in &seeds {
                for (ci, si, config) in &combined {
                    let index = u32::try_from(slots.len()).unwrap_or(u32::MAX);
                    slots.push(Slot {
                        index,
                        controller: c_labels[*ci].clone(),
                        scenario: s_labels[*si].clone(),
                        seed,
                        repeat,
                        config: TrialConfig {
                            seed: Some(seed),
                            ..config.clone()
                        },
                    });
                }
            }
        }
        Ok(slots)
    }

    /// The plan's trial count once its size is checked (entries per list, trials in all, its
    /// name and board): what may be known of a plan before it is expanded.
    pub fn checked_size(&self) -> Result<u64, PlanErrors> {
        let mut errs = Vec::new();
        let total = self.check_size(&mut errs)?;
        if errs.is_empty() {
            Ok(total)
        } else {
            Err(PlanErrors(errs))
        }
    }

    /// The plan's size: entries per list and trials in all within bounds (else the errors so
    /// far, at once); its name and board into `errs`; the trial count.
    fn check_size(&self, errs: &mut Vec<FieldError>) -> Result<u64, PlanErrors> {
        let crowded: Vec<FieldError> = [
            ("controllers", self.controllers.len()),
            ("scenarios", self.scenarios.len()),
        ]
        .into_iter()
        .filter(|(_, n)| *n > MAX_ENTRIES)
        .map(|(field, n)| FieldError {
            field: field.into(),
            message: format!("{n} entries; a plan holds at most {MAX_ENTRIES}"),
        })
        .collect();
        if !crowded.is_empty() {
            return Err(PlanErrors(crowded));
        }
        if self.name.trim().is_empty() {
            bad(errs, "name".into(), "must not be empty".into());
        } else if self.name.chars().count() > MAX_NAME_CHARS {
            let message = format!(
                "is {} characters; a plan's name has at most {MAX_NAME_CHARS}",
                self.name.chars().count()
            );
            bad(errs, "name".into(), message);
        }
        if let Err(e) = BoardSpec::parse(&self.board) {
            bad(errs, "board".into(), e);
        }
        match self.trial_count() {
            Some(t) if t <= MAX_TRIALS as u64 => Ok(t),
            total => {
                let shown = total.map_or_else(|| "more than 2^64".to_string(), |t| t.to_string());
                let message = format!(
                    "the plan has {shown} trials (seeds × repeats × controllers × scenarios); \
                     at most {MAX_TRIALS}"
                );
                bad(errs, "seeds".into(), message);
                Err(PlanErrors(std::mem::take(errs)))
            }
        }
    }

    /// Seeds (some, each once), repeats, and that both lists have entries.
    fn check_top(&self, errs: &mut Vec<FieldError>, seeds: &[u64]) {
        if seeds.is_empty() {
            let message = "no seeds: give a count ≥ 1 or a non-empty list";
            bad(errs, "seeds".into(), message.into());
        }
        let mut sorted = seeds.to_vec();
        sorted.sort_unstable();
        if sorted.windows(2).any(|w| w[0] == w[1]) {
            let message = "a seed appears twice; use repeats for repetitions";
            bad(errs, "seeds".into(), message.into());
        }
        if self.repeats == 0 {
            bad(errs, "repeats".into(), "must be ≥ 1".into());
        }
        if let Some(e) = self.worker_class.as_deref().and_then(class_error) {
            bad(errs, "worker_class".into(), e);
        }
        if self.controllers.is_empty() {
            bad(errs, "controllers".into(), "no controllers".into());
        }
        if self.scenarios.is_empty() {
            bad(errs, "scenarios".into(), "no scenarios".into());
        }
    }

    /// Each entry sets only what is its own: a controller entry its controller (and maybe a
    /// board), a scenario entry its scenario; seeds and the board belong to the plan.
    fn check_entries(&self, errs: &mut Vec<FieldError>) {
        owned(errs, &self.base, "base");
        // Names reach the report, the dashboard and either catalog (PostgreSQL stores no NUL).
        let names = std::iter::once(("name".to_string(), Some(&self.name)))
            .chain(
                self.controllers
                    .iter()
                    .enumerate()
                    .map(|(i, c)| (format!("controllers[{i}].name"), c.name.as_ref())),
            )
            .chain(
                self.scenarios
                    .iter()
                    .enumerate()
                    .map(|(i, s)| (format!("scenarios[{i}].name"), s.name.as_ref())),
            );
        for (field, name) in names {
            if name.is_some_and(|n| n.chars().any(char::is_control)) {
                bad(errs, field, "must not hold control characters".into());
            }
        }
        for (i, c) in self.controllers.iter().enumerate() {
            let path = format!("controllers[{i}]");
            owned(errs, &c.config, &path);
            if c.config.controller.is_none() {
                let message = "missing: clf, clf-no-attenuation, pid or board";
                bad(errs, format!("{path}.controller"), message.into());
            }
            if c.config.scenario.is_some() || c.config.schedule.is_some() {
                let message = "scenarios belong in [[scenarios]]";
                bad(errs, format!("{path}.scenario"), message.into());
            }
        }
        for (i, s) in self.scenarios.iter().enumerate() {
            let path = format!("scenarios[{i}]");
            owned(errs, &s.config, &path);
            if s.config.controller.is_some() {
                let message = "controllers belong in [[controllers]]";
                bad(errs, format!("{path}.controller"), message.into());
            }
            if s.config.scenario.is_none() && s.config.schedule.is_none() {
                let message = "missing: a preset name or a schedule";
                bad(errs, format!("{path}.scenario"), message.into());
            }
        }
    }

    /// Every controller × scenario as the trial it flies, each checked. The most specific entry
    /// wins: base < scenario < controller (a controller's parameter set is what is under test; a
    /// scenario's overrides are the experiment's defaults).
    fn combine(&self, seed: Option<u64>) -> Result<Vec<(usize, usize, TrialConfig)>, PlanErrors> {
        let mut errs = Vec::new();
        let mut combined = Vec::new();
        for (si, s) in self.scenarios.iter().enumerate() {
            for (ci, c) in self.controllers.iter().enumerate() {
                let mut config = c
                    .config
                    .clone()
                    .over(s.config.clone().over(self.base.clone()));
                if config.board.is_none() {
                    config.board = Some(self.board.clone());
                }
                config.seed = seed;
                if let Err(e) = config.check() {
                    for fe in e.0 {
                        errs.push(FieldError {
                            field: format!("controllers[{ci}] × scenarios[{si}]: {}", fe.field),
                            message: fe.message,
                        });
                    }
                }
                combined.push((ci, si, config));
            }
        }
        if errs.is_empty() {
            Ok(combined)
        } else {
            Err(PlanErrors(errs))
        }
    }

    /// Trials the plan expands to (seeds × repeats × controllers × scenarios); `None` past
    /// `u64`.
    pub fn trial_count(&self) -> Option<u64> {
        [
            u64::from(self.repeats),
            self.controllers.len() as u64,
            self.scenarios.len() as u64,
        ]
        .into_iter()
        .try_fold(self.seeds.len(), u64::checked_mul)
    }

    /// The plan with its seeds written out, as stored in the catalog (so a resumed batch runs
    /// exactly what was planned, whatever `--seeds` says the second time).
    /// A count too large for any plan is left as it is, for [`Plan::expand`] to refuse.
    pub fn resolved(&self) -> Self {
        let seeds = match &self.seeds {
            Seeds::Count(n) if *n > MAX_TRIALS as u64 => Seeds::Count(*n),
            s => Seeds::List(s.to_vec()),
        };
        Self {
            seeds,
            ..self.clone()
        }
    }
}

fn label(e: &Entry, fallback: Option<&str>, kind: &str, i: usize) -> String {
    match (&e.name, fallback) {
        (Some(n), _) => n.clone(),
        (None, Some(f)) => f.to_string(),
        (None, None) => format!("{kind}-{i}"),
    }
}

fn bad(errs: &mut Vec<FieldError>, field: String, message: String) {
    errs.push(FieldError { field, message });
}

/// What no entry but the plan itself sets: seeds, and the board outside a controller entry
/// (which may fly a board of its own: a user's board program against the paper's controllers).
fn owned(errs: &mut Vec<FieldError>, c: &TrialConfig, path: &str) {
    if c.board.is_some() && !path.starts_with("controllers[") {
        let message = "the board is set at the top of the plan, or per controller entry";
        bad(errs, format!("{path}.board"), message.into());
    }
    if c.seed.is_some() {
        let message = "seeds are set once, by `seeds` at the top of the plan";
        bad(errs, format!("{path}.seed"), message.into());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SKETCH: &str = r#"
name = "clf-vs-pid"
board = "in-process"
seeds = [1, 2, 3, 4, 5]
repeats = 1
[base]
sensors = "realistic"
rate_hz = 1000
[[controllers]]
name = "clf"
controller = "clf"
clf = { delta = 0.12 }
[[controllers]]
name = "pid"
controller = "pid"
[[scenarios]]
scenario = "paper-exp1"
"#;

    #[test]
    fn the_sketch_expands_seed_major() {
        let plan = Plan::from_toml(SKETCH).unwrap();
        let slots = plan.expand().unwrap();
        assert_eq!(slots.len(), 10);
        let order: Vec<(&str, u64)> = slots
            .iter()
            .map(|s| (s.controller.as_str(), s.seed))
            .collect();
        assert_eq!(
            &order[..4],
            &[("clf", 1), ("pid", 1), ("clf", 2), ("pid", 2)]
        );
        assert!(slots.iter().enumerate().all(|(i, s)| s.index as usize == i));
        let clf = &slots[0].config;
        assert_eq!(clf.clf.delta, Some(0.12));
        assert_eq!(clf.sensors, Some(rig_core::config::Sensors::Realistic));
        assert_eq!(clf.board.as_deref(), Some("in-process"));
        assert_eq!(slots[3].config.seed, Some(2));
        assert_eq!(slots[3].config.clf.delta, None);
    }

    #[test]
    fn seed_count_means_one_to_n() {
        let plan =
            Plan::from_toml(&SKETCH.replace("seeds = [1, 2, 3, 4, 5]", "seeds = 3")).unwrap();
        assert_eq!(plan.seeds.to_vec(), vec![1, 2, 3]);
        assert_eq!(plan.resolved().seeds, Seeds::List(vec![1, 2, 3]));
    }

    #[test]
    fn a_misspelt_field_in_an_entry_is_refused() {
        let text = SKETCH.replace("clf = { delta = 0.12 }", "clf = { delat = 0.12 }");
        assert!(Plan::from_toml(&text).unwrap_err().contains("delat"));
        let text = SKETCH.replace("scenario = \"paper-exp1\"", "scenaro = \"paper-exp1\"");
        assert!(Plan::from_toml(&text).unwrap_err().contains("scenaro"));
    }

    #[test]
    fn every_problem_is_reported_with_its_field() {
        let text = SKETCH
            .replace("seeds = [1, 2, 3, 4, 5]", "seeds = [1, 1]")
            .replace("name = \"pid\"", "name = \"clf\"")
            .replace("board = \"in-process\"", "board = \"floppy\"");
        let errs = Plan::from_toml(&text).unwrap().expand().unwrap_err();
        let fields: Vec<&str> = errs.0.iter().map(|e| e.field.as_str()).collect();
        assert!(fields.contains(&"board"), "{fields:?}");
        assert!(fields.contains(&"seeds"), "{fields:?}");
        assert!(fields.contains(&"controllers[1].name"), "{fields:?}");
    }

    #[test]
    fn bad_values_name_the_entry() {
        let text = SKETCH.replace("delta = 0.12", "delta = -1.0");
        let errs = Plan::from_toml(&text).unwrap().expand().unwrap_err();
        assert_eq!(errs.0.len(), 1, "{errs}");
        assert_eq!(errs.0[0].field, "controllers[0] × scenarios[0]: clf.delta");
    }

    #[test]
    fn a_board_controller_entry_carries_its_params_and_a_stray_one_is_named() {
        let text = format!(
            "{SKETCH}[[controllers]]\nname = \"mine\"\ncontroller = \"board\"\n\
             board = \"exec:my-board\"\nparams = {{ omega_n = 15.0 }}\n"
        );
        let slots = Plan::from_toml(&text).unwrap().expand().unwrap();
        let mine = slots.iter().find(|s| s.controller == "mine").unwrap();
        assert_eq!(mine.config.params.get("omega_n"), Some(&15.0));
        assert!(
            slots
                .iter()
                .filter(|s| s.controller != "mine")
                .all(|s| s.config.params.is_empty())
        );
        // On a paper controller the table is an error naming the entry.
        let text = SKETCH.replace(
            "controller = \"pid\"\n",
            "controller = \"pid\"\nparams = { kp = 1.0 }\n",
        );
        let errs = Plan::from_toml(&text).unwrap().expand().unwrap_err();
        assert_eq!(errs.0.len(), 1, "{errs}");
        assert_eq!(errs.0[0].field, "controllers[1] × scenarios[0]: params");
    }

    #[test]
    fn controller_parameters_override_scenario_parameters() {
        let text = format!("{SKETCH}clf = {{ delta = 0.5, alpha = 3.0 }}\n");
        let slots = Plan::from_toml(&text).unwrap().expand().unwrap();
        assert_eq!(slots[0].config.clf.delta, Some(0.12), "clf's own δ wins");
        assert_eq!(
            slots[0].config.clf.alpha,
            Some(3.0),
            "the scenario's α fills in"
        );
        assert_eq!(
            slots[1].config.clf.delta,
            Some(0.5),
            "pid inherits the scenario's δ"
        );
    }

    #[test]
    fn the_paper_plan_uses_each_experiments_delta() {
        let slots = Plan::paper(10).expand().unwrap();
        assert_eq!(slots.len(), 3 * 2 * 10);
        for s in &slots {
            let want = if s.scenario == "paper-exp1" {
                0.12
            } else {
                0.5
            };
            assert_eq!(s.config.clf.delta, Some(want), "{s:?}");
            assert_eq!(s.config.rate_hz, Some(1000.0));
            assert_eq!(s.config.sensors, Some(rig_core::config::Sensors::Realistic));
        }
        let mut labels = Plan::paper(1).controller_labels();
        labels.sort();
        assert_eq!(labels, ["clf", "clf-no-attenuation", "pid"]);
    }

    #[test]
    fn a_plan_round_trips_through_json() {
        let plan = Plan::from_toml(SKETCH).unwrap();
        let json = serde_json::to_string(&plan).unwrap();
        let back: Plan = serde_json::from_str(&json).unwrap();
        assert_eq!(back, plan);
    }

    #[test]
    fn a_huge_seed_count_is_an_error_before_anything_is_listed() {
        for seeds in [1u64 << 40, u64::MAX] {
            let mut plan = Plan::paper(1);
            plan.seeds = Seeds::Count(seeds);
            // A wrapping product (2^64 / 6 × 6 seeds) must not come out small either.
            let e = plan.expand().unwrap_err();
            assert_eq!(e.0.len(), 1, "{e}");
            assert_eq!(e.0[0].field, "seeds");
            assert!(e.0[0].message.contains("at most"), "{e}");
            assert_eq!(plan.resolved().seeds, Seeds::Count(seeds));
        }
        let mut plan = Plan::paper(1);
        plan.repeats = u32::MAX;
        plan.seeds = Seeds::Count(u64::MAX / u64::from(u32::MAX) + 1);
        assert_eq!(plan.expand().unwrap_err().0[0].field, "seeds");
    }

    #[test]
    fn the_shipped_ardupilot_comparison_flies_arducopter_with_its_parameters() {
        let plan = Plan::from_toml(include_str!(
            "../../../../docs/examples/ardupilot-vs-paper.toml"
        ))
        .unwrap();
        let slots = plan.expand().unwrap();
        assert_eq!(
            slots.len(),
            5 * 2 * 10,
            "5 controllers × 2 scenarios × 10 seeds"
        );
        let tuned = slots
            .iter()
            .find(|s| s.controller.starts_with("ardupilot (tuned"))
            .unwrap();
        match tuned.config.check().unwrap().board {
            rig_core::config::BoardSpec::Ardupilot { bin, params, .. } => {
                assert_eq!(bin, "target/ardupilot/arducopter");
                assert!(
                    params.contains(&("ATC_RAT_RLL_P".to_string(), "0.2025".to_string())),
                    "{params:?}"
                );
            }
            other => panic!("{other}"),
        }
    }

    #[test]
    fn the_shipped_stacks_comparison_flies_each_stack_on_its_own_clock() {
        let plan = Plan::from_toml(include_str!(
            "../../../../docs/examples/stacks-vs-paper.toml"
        ))
        .unwrap();
        let slots = plan.expand().unwrap();
        assert_eq!(
            slots.len(),
            6 * 2 * 10,
            "6 controllers × 2 scenarios × 10 seeds"
        );
        let mut boards = std::collections::BTreeMap::new();
        for s in &slots {
            let spec = s.config.check().unwrap();
            boards.insert(spec.board.to_string(), spec.timing);
        }
        use rig_core::config::Timing::{Lockstep, RealTime};
        let want = [
            ("ardupilot:target/ardupilot/arducopter", Lockstep),
            ("betaflight:target/betaflight/betaflight_SITL.elf", RealTime),
            ("in-process", Lockstep),
            ("px4:target/px4/bin/px4", Lockstep),
        ];
        assert_eq!(
            boards.into_iter().collect::<Vec<_>>(),
            want.map(|(b, t)| (b.to_string(), t))
        );
    }

    #[test]
    fn the_shipped_motor_lag_study_expands_to_every_controller_and_lag() {
        let plan = Plan::from_toml(include_str!(
            "../../../../docs/examples/motor-lag-sensitivity.toml"
        ))
        .unwrap();
        let slots = plan.expand().unwrap();
        assert_eq!(
            slots.len(),
            3 * 10 * 3,
            "3 controllers × 10 scenarios × 3 seeds"
        );
        let lags: std::collections::BTreeSet<String> = slots
            .iter()
            .map(|s| format!("{:?}", s.config.motor_time_constant_s))
            .collect();
        assert_eq!(lags.len(), 5, "{lags:?}");
        for s in &slots {
            let want = if s.scenario.starts_with("exp1") {
                0.12
            } else {
                0.5
            };
            assert_eq!(s.config.clf.delta, Some(want), "{}", s.scenario);
        }
    }
}
