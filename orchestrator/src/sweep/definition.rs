//! The sweep file (TOML) and the cases it expands to: configs x variants x seeds x strength
//! scales, in that order (docs/results.md, "Sweeps", lists the keys).
//!
//! ```toml
//! configs = ["../mono100.toml", "../mono1000.toml"]  # relative to the sweep file
//! seed_count = 3               # each config's [run] seed and the next two (default 1)
//! # seeds = [7, 8, 9]          # or the same explicit seeds for every config
//! strength_scales = [1e-2, 1e-3]   # multiply the config's [dem] strength_scale (default [1.0])
//! [overrides]                  # merged into every case's config, section by section
//! coupling = { saturation_interval = 0.01 }
//! [[variants]]                 # optional: the whole set again with these overrides on top
//! name = "tolerance-5e-4"
//! overrides = { dem = { unbalanced_force_tolerance = 5e-4 } }
//! ```

use super::SweepError;
use run_config::{ConfigError, RunConfig};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The sweep file as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    configs: Vec<String>,
    #[serde(default)]
    seed_count: Option<u64>,
    #[serde(default)]
    seeds: Option<Vec<u64>>,
    #[serde(default = "unit_scale")]
    strength_scales: Vec<f64>,
    #[serde(default)]
    overrides: toml::Table,
    #[serde(default)]
    variants: Vec<VariantFile>,
}

fn unit_scale() -> Vec<f64> {
    vec![1.0]
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct VariantFile {
    name: String,
    #[serde(default)]
    overrides: toml::Table,
}

/// The name of the only variant of a sweep that defines none.
pub const DEFAULT_VARIANT: &str = "default";

/// Keys a sweep sets itself, refused in `overrides` (`section`, `key`).
const SWEPT_KEYS: [(&str, &str); 2] = [("run", "seed"), ("dem", "strength_scale")];

/// One run of the sweep.
#[derive(Clone, Debug)]
pub struct Case {
    /// `[run] name` of its config.
    pub config: String,
    /// The variant's name ([`DEFAULT_VARIANT`] without variants).
    pub variant: String,
    /// `[run] seed` (the packing generation seed).
    pub seed: u64,
    /// `[dem] strength_scale` of the run: the config's times the sweep's scale.
    pub strength_scale: f64,
    /// Results directory, relative to the sweep directory:
    /// `<config>/<variant>/seed-<seed>/strength-<scale>`.
    pub dir: PathBuf,
    /// The case's config (`case.toml`): the config file with the overrides merged in, the
    /// seed and strength scale set, relative paths made absolute; for a generated packing,
    /// `[run] packing` naming the shared one ([`SharedPacking::CASE_PATH`]).
    pub config_text: String,
    /// Index in [`Sweep::packings`] of the packing this case shares with the other strength
    /// scales of its seed; `None` when the config names a packing file.
    pub packing: Option<usize>,
}

/// A packing generated once for every strength scale of one config, variant and seed: the
/// strength scale sets the bonds' strengths, never the packing, so the cases that differ only
/// in it run on one packing (the generation, often most of a case, is paid once per seed).
#[derive(Debug)]
pub struct SharedPacking {
    /// Its directory, relative to the sweep directory: `<config>/<variant>/seed-<seed>`; the
    /// packing is written into `packing/` there, as a run writes its own.
    pub dir: PathBuf,
    /// The config it is generated from (`packing.toml` there): a case's config without the
    /// sweep's strength scale and without `[run] packing`.
    pub config_text: String,
}

impl SharedPacking {
    /// `[run] packing` of the cases sharing it, relative to the case's directory (where
    /// `case.toml` lies), so the sweep directory can be moved.
    pub const CASE_PATH: &'static str = "../packing/packing.csv";
    /// The config file the packing was generated from; written once the packing is complete.
    pub const CONFIG: &'static str = "packing.toml";
    /// The wall time of its generation (`{"wall_s": ...}`), for `costs.csv`.
    pub const TIMING: &'static str = "generation.json";
}

/// The expanded sweep: every case, in the order of the file.
#[derive(Debug)]
pub struct Sweep {
    /// The cases: configs, then variants, then seeds, then strength scales.
    pub cases: Vec<Case>,
    /// The packings generated for the sweep, one per config, variant and seed.
    pub packings: Vec<SharedPacking>,
    /// Variants in file order (for the tables).
    pub variants: Vec<String>,
}

impl Sweep {
    /// Reads the sweep file at `path` and the configs it names, and builds every case's config
    /// (each checked as `orchestrator run` would).
    pub fn read(path: &Path) -> Result<Self, SweepError> {
        let definition = |source| SweepError::Definition {
            path: path.to_path_buf(),
            source,
        };
        let file: SweepFile =
            protocol::config::read_toml(path, |_: &SweepFile| Ok(())).map_err(definition)?;
        let dir = path.parent().unwrap_or(Path::new("."));
        Self::expand(&file, dir).map_err(definition)
    }

    fn expand(file: &SweepFile, dir: &Path) -> Result<Self, ConfigError> {
        if file.configs.is_empty() {
            return Err(invalid("configs", "[]", "name at least one config file"));
        }
        if file.strength_scales.is_empty()
            || file
                .strength_scales
                .iter()
                .any(|s| !s.is_finite() || *s <= 0.0)
        {
            return Err(invalid(
                "strength_scales",
                format!("{:?}", file.strength_scales),
                "must be finite values > 0, at least one",
            ));
        }
        let seeds = SeedChoice::of(file)?;
        let mut variants: Vec<(String, toml::Table)> = file
            .variants
            .iter()
            .map(|v| (v.name.clone(), v.overrides.clone()))
            .collect();
        if variants.is_empty() {
            variants.push((DEFAULT_VARIANT.to_string(), toml::Table::new()));
        }
        for (i, (name, overrides)) in variants.iter().enumerate() {
            if !is_dir_name(name) {
                return Err(invalid(
                    "variants.name",
                    name,
                    "letters, digits, '-', '_' and '.' only (it names a directory)",
                ));
            }
            if variants[..i].iter().any(|(n, _)| n == name) {
                return Err(invalid("variants.name", name, "names must differ"));
            }
            refuse_swept_keys(overrides, "variants.overrides")?;
        }
        refuse_swept_keys(&file.overrides, "overrides")?;

        let mut cases = Vec::new();
        let mut packings = Vec::new();
        let mut names: Vec<String> = Vec::new();
        for config in &file.configs {
            let config_path = dir.join(config);
            let text = std::fs::read_to_string(&config_path).map_err(|source| ConfigError::Io {
                path: config_path.display().to_string(),
                source,
            })?;
            let base_table: toml::Table =
                toml::from_str(&text).map_err(|source| ConfigError::Parse {
                    path: Some(config_path.display().to_string()),
                    source: Box::new(source),
                })?;
            let base = RunConfig::from_toml_str(&text).map_err(|e| e.in_file(&config_path))?;
            let name = base.run.name.clone();
            if !is_dir_name(&name) {
                return Err(invalid(
                    "configs",
                    format!("{config} ([run] name = {name:?})"),
                    "the run name names a directory: letters, digits, '-', '_' and '.' only",
                ));
            }
            if names.contains(&name) {
                return Err(invalid(
                    "configs",
                    config,
                    "two configs have the same [run] name",
                ));
            }
            names.push(name.clone());
            let config_dir = config_path.parent().unwrap_or(Path::new("."));
            let seeds = seeds.for_config(base.run.seed);
            for (variant, variant_overrides) in &variants {
                let mut table = base_table.clone();
                merge(&mut table, &file.overrides);
                merge(&mut table, variant_overrides);
                make_paths_absolute(&mut table, config_dir);
                let merged = RunConfig::from_toml_str(&to_text(&table)?)
                    .map_err(|e| e.in_file(&config_path))?;
                if !merged.run.packing.is_empty() && seeds.len() > 1 {
                    return Err(invalid(
                        "seeds",
                        format!("{} seeds for {config}", seeds.len()),
                        "the config names a packing file ([run] packing), so the seed would not \
                         change it; give one seed or let the run generate its packing",
                    ));
                }
                let generated = merged.run.packing.is_empty();
                for &seed in &seeds {
                    let mut seeded = table.clone();
                    set(
                        &mut seeded,
                        "run",
                        "seed",
                        toml::Value::Integer(seed_value(seed)?),
                    );
                    let seed_dir = PathBuf::from(&name)
                        .join(variant)
                        .join(format!("seed-{seed}"));
                    let packing = generated.then_some(packings.len());
                    if generated {
                        packings.push(SharedPacking {
                            dir: seed_dir.clone(),
                            config_text: to_text(&seeded)?,
                        });
                        set(
                            &mut seeded,
                            "run",
                            "packing",
                            toml::Value::String(SharedPacking::CASE_PATH.into()),
                        );
                    }
                    for &scale in &file.strength_scales {
                        let strength_scale = merged.dem.strength_scale * scale;
                        let mut case = seeded.clone();
                        set(
                            &mut case,
                            "dem",
                            "strength_scale",
                            toml::Value::Float(strength_scale),
                        );
                        let config_text = to_text(&case)?;
                        RunConfig::from_toml_str(&config_text)
                            .map_err(|e| e.in_file(&config_path))?;
                        cases.push(Case {
                            config: name.clone(),
                            variant: variant.clone(),
                            seed,
                            strength_scale,
                            dir: seed_dir.join(format!("strength-{}", scale_name(strength_scale))),
                            config_text,
                            packing,
                        });
                    }
                }
            }
        }
        Ok(Self {
            cases,
            packings,
            variants: variants.into_iter().map(|(n, _)| n).collect(),
        })
    }
}

/// `seed_count` or `seeds`.
enum SeedChoice {
    Count(u64),
    Explicit(Vec<u64>),
}

impl SeedChoice {
    fn of(file: &SweepFile) -> Result<Self, ConfigError> {
        match (&file.seed_count, &file.seeds) {
            (Some(_), Some(_)) => Err(invalid(
                "seeds",
                "seeds and seed_count",
                "give one of the two",
            )),
            (Some(0), None) => Err(invalid("seed_count", 0, "must be at least 1")),
            (Some(n), None) => Ok(Self::Count(*n)),
            (None, Some(s)) if s.is_empty() => Err(invalid("seeds", "[]", "name at least one")),
            (None, Some(s)) => {
                if s.iter().enumerate().any(|(i, a)| s[..i].contains(a)) {
                    return Err(invalid("seeds", format!("{s:?}"), "seeds must differ"));
                }
                Ok(Self::Explicit(s.clone()))
            }
            (None, None) => Ok(Self::Count(1)),
        }
    }

    fn for_config(&self, config_seed: u64) -> Vec<u64> {
        match self {
            Self::Count(n) => (0..*n).map(|i| config_seed.wrapping_add(i)).collect(),
            Self::Explicit(s) => s.clone(),
        }
    }
}

/// A strength scale as a directory name: Rust's shortest exponent form (`1e-3`, `2.5e-4`,
/// `1e0`), which names each distinct value differently.
pub fn scale_name(scale: f64) -> String {
    format!("{scale:e}")
}

fn seed_value(seed: u64) -> Result<i64, ConfigError> {
    i64::try_from(seed).map_err(|_| invalid("seeds", seed, "TOML integers stop at 2^63 - 1"))
}

fn is_dir_name(name: &str) -> bool {
    !name.is_empty()
        && name != "."
        && name != ".."
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

fn invalid(key: &str, value: impl std::fmt::Display, reason: &str) -> ConfigError {
    ConfigError::invalid(key, value, reason)
}

fn refuse_swept_keys(overrides: &toml::Table, where_: &str) -> Result<(), ConfigError> {
    for (section, key) in SWEPT_KEYS {
        if overrides
            .get(section)
            .and_then(toml::Value::as_table)
            .is_some_and(|t| t.contains_key(key))
        {
            return Err(invalid(
                &format!("{where_}.{section}.{key}"),
                "set",
                "the sweep sets it (seeds, strength_scales)",
            ));
        }
    }
    Ok(())
}

/// Merges `overrides` into `table`: sub-tables key by key, any other value replaced.
fn merge(table: &mut toml::Table, overrides: &toml::Table) {
    for (key, value) in overrides {
        match (table.get_mut(key), value) {
            (Some(toml::Value::Table(into)), toml::Value::Table(from)) => merge(into, from),
            _ => {
                table.insert(key.clone(), value.clone());
            }
        }
    }
}

fn set(table: &mut toml::Table, section: &str, key: &str, value: toml::Value) {
    let section = table
        .entry(section)
        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    if let toml::Value::Table(t) = section {
        t.insert(key.to_string(), value);
    }
}

/// The file paths of a config (`[run] packing`, `[network] boundary_layer_packing`, program
/// paths with a `/` in `[processes]`) taken from `dir` and made absolute, so the case config
/// works from its own directory.
fn make_paths_absolute(table: &mut toml::Table, dir: &Path) {
    let absolute = |value: &mut toml::Value, only_with_slash: bool| {
        if let toml::Value::String(s) = value {
            let p = Path::new(s.as_str());
            if s.is_empty() || p.is_absolute() || (only_with_slash && !s.contains('/')) {
                return;
            }
            let joined = dir.join(p);
            *s = std::fs::canonicalize(&joined)
                .unwrap_or(joined)
                .display()
                .to_string();
        }
    };
    let mut at = |section: &str, key: &str, only_with_slash: bool| {
        if let Some(v) = table
            .get_mut(section)
            .and_then(toml::Value::as_table_mut)
            .and_then(|t| t.get_mut(key))
        {
            absolute(v, only_with_slash);
        }
    };
    at("run", "packing", false);
    at("network", "boundary_layer_packing", false);
    if let Some(processes) = table
        .get_mut("processes")
        .and_then(toml::Value::as_table_mut)
    {
        for role in ["pnm", "dem"] {
            if let Some(v) = processes
                .get_mut(role)
                .and_then(toml::Value::as_table_mut)
                .and_then(|t| t.get_mut("program"))
            {
                absolute(v, true);
            }
        }
    }
}

fn to_text(table: &toml::Table) -> Result<String, ConfigError> {
    toml::to_string(table).map_err(|e| invalid("overrides", e, "cannot be written as TOML"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    fn scratch(tag: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("drysim-sweepdef-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("cfg")).unwrap();
        write(
            &dir.join("cfg"),
            "a.toml",
            "[run]\nname = \"a\"\nseed = 10\n[dem]\nstrength_scale = 0.5\n[network]\nboundary_layer_packing = \"bl.csv\"\n",
        );
        write(&dir.join("cfg"), "bl.csv", "id,x,y,z,radius\n");
        write(
            &dir.join("cfg"),
            "given.toml",
            "[run]\nname = \"given\"\npacking = \"bl.csv\"\n",
        );
        dir
    }

    #[test]
    fn cases_expand_in_file_order_with_seed_scale_overrides_and_absolute_paths() {
        let dir = scratch("expand");
        let sweep = write(
            &dir,
            "s.toml",
            "configs = [\"cfg/a.toml\"]\nseed_count = 2\nstrength_scales = [1e-2, 2e-3]\n\
             [overrides]\ncoupling = { saturation_interval = 0.01 }\n\
             [[variants]]\nname = \"base\"\n\
             [[variants]]\nname = \"tight\"\noverrides = { dem = { unbalanced_force_tolerance = 5e-4 } }\n",
        );
        let s = Sweep::read(&sweep).unwrap();
        let dirs: Vec<String> = s
            .cases
            .iter()
            .map(|c| c.dir.display().to_string())
            .collect();
        assert_eq!(
            dirs,
            [
                "a/base/seed-10/strength-5e-3",
                "a/base/seed-10/strength-1e-3",
                "a/base/seed-11/strength-5e-3",
                "a/base/seed-11/strength-1e-3",
                "a/tight/seed-10/strength-5e-3",
                "a/tight/seed-10/strength-1e-3",
                "a/tight/seed-11/strength-5e-3",
                "a/tight/seed-11/strength-1e-3",
            ]
        );
        let last = RunConfig::from_toml_str(&s.cases[7].config_text).unwrap();
        assert_eq!(last.run.seed, 11);
        assert_eq!(last.dem.strength_scale, 0.5 * 2e-3);
        assert_eq!(last.dem.unbalanced_force_tolerance, 5e-4);
        assert_eq!(last.coupling.saturation_interval, 0.01);
        let bl = Path::new(&last.network.boundary_layer_packing);
        assert!(bl.is_absolute() && bl.ends_with("cfg/bl.csv"), "{bl:?}");
        let first = RunConfig::from_toml_str(&s.cases[0].config_text).unwrap();
        assert_eq!(
            first.dem.unbalanced_force_tolerance,
            RunConfig::default().dem.unbalanced_force_tolerance
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_sweeps_are_refused_naming_the_key() {
        let dir = scratch("bad");
        for (text, key) in [
            ("configs = []\n", "configs"),
            ("configs = [\"cfg/a.toml\"]\nstrength_scales = [0.0]\n", "strength_scales"),
            ("configs = [\"cfg/a.toml\"]\nseeds = [1]\nseed_count = 2\n", "seeds"),
            ("configs = [\"cfg/a.toml\"]\nseeds = [1, 1]\n", "seeds"),
            ("configs = [\"cfg/a.toml\"]\n[overrides]\ndem = { strength_scale = 1.0 }\n", "overrides.dem.strength_scale"),
            ("configs = [\"cfg/a.toml\"]\n[[variants]]\nname = \"a/b\"\n", "variants.name"),
            ("configs = [\"cfg/a.toml\", \"cfg/a.toml\"]\n", "configs"),
            ("configs = [\"cfg/a.toml\"]\n[overrides]\ndem = { unbalanced_force_tolerance = -1.0 }\n", "unbalanced_force_tolerance"),
            ("configs = [\"cfg/a.toml\"]\nsede_count = 2\n", "sede_count"),
            ("configs = [\"cfg/given.toml\"]\nseed_count = 2\n", "[run] packing"),
        ] {
            let path = write(&dir, "s.toml", text);
            let e = output::logging::report(&Sweep::read(&path).unwrap_err());
            assert!(e.contains(key) && e.contains("s.toml"), "{text}: {e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn scale_names_are_short_and_distinct() {
        assert_eq!(scale_name(1e-3), "1e-3");
        assert_eq!(scale_name(2e-3), "2e-3");
        assert_eq!(scale_name(1.0), "1e0");
        assert_eq!(scale_name(2.5e-4), "2.5e-4");
        assert_ne!(scale_name(0.1 + 0.2), scale_name(0.3));
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(200))]
        /// Any sweep file built from the format's pieces, valid or not, and any stray text is
        /// read without a panic; an accepted one has configs x variants x seeds x scales cases,
        /// each with its own directory inside the sweep's.
        #[test]
        fn any_sweep_file_is_read_or_refused_and_accepted_ones_expand_fully(
            pieces in proptest::collection::vec(
                proptest::prop_oneof![
                    proptest::strategy::Just("configs = [\"cfg/a.toml\"]\n".to_string()),
                    proptest::strategy::Just("configs = [\"cfg/a.toml\", \"cfg/given.toml\"]\n".to_string()),
                    proptest::strategy::Just("configs = []\n".to_string()),
                    proptest::strategy::Just("seed_count = 2\n".to_string()),
                    proptest::strategy::Just("seed_count = 0\n".to_string()),
                    proptest::strategy::Just("seeds = [1, 5]\n".to_string()),
                    proptest::strategy::Just("strength_scales = [1e-3, 2e-3]\n".to_string()),
                    proptest::strategy::Just("strength_scales = [-1.0]\n".to_string()),
                    proptest::strategy::Just("strength_scales = [nan]\n".to_string()),
                    proptest::strategy::Just("[overrides]\ncoupling = { max_steps = 3 }\n".to_string()),
                    proptest::strategy::Just("[overrides]\nrun = { seed = 3 }\n".to_string()),
                    proptest::strategy::Just("[[variants]]\nname = \"v1\"\n".to_string()),
                    proptest::strategy::Just("[[variants]]\nname = \"..\"\n".to_string()),
                    "[ -~]{0,12}\n",
                ],
                0..8,
            )
        ) {
            let dir = scratch(&format!("prop-{}", pieces.len()));
            let path = write(&dir, "sweep.toml", &pieces.concat());
            if let Ok(sweep) = Sweep::read(&path) {
                let configs: std::collections::BTreeSet<&str> =
                    sweep.cases.iter().map(|c| c.config.as_str()).collect();
                let seeds: std::collections::BTreeSet<(&str, u64)> =
                    sweep.cases.iter().map(|c| (c.config.as_str(), c.seed)).collect();
                // A case's strength scale is the config's times the swept one: count per config.
                let scales: std::collections::BTreeSet<(&str, u64)> = sweep
                    .cases
                    .iter()
                    .map(|c| (c.config.as_str(), c.strength_scale.to_bits()))
                    .collect();
                let n = configs.len().max(1);
                proptest::prop_assert_eq!(seeds.len() % n, 0);
                proptest::prop_assert_eq!(scales.len() % n, 0);
                proptest::prop_assert_eq!(
                    sweep.cases.len(),
                    configs.len() * sweep.variants.len().max(1) * (seeds.len() / n) * (scales.len() / n)
                );
                let dirs: std::collections::BTreeSet<&PathBuf> =
                    sweep.cases.iter().map(|c| &c.dir).collect();
                proptest::prop_assert_eq!(dirs.len(), sweep.cases.len(), "one directory per case");
            }
            let _ = std::fs::remove_dir_all(&dir);
        }
    }

    /// The sweep files shipped in configs/sweeps/ are what the docs tell researchers to run:
    /// each must read, with every case's config checked as `orchestrator run` checks it.
    #[test]
    fn every_shipped_sweep_file_reads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/sweeps");
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "toml"))
            .collect();
        files.sort();
        assert!(files.len() >= 5, "{files:?}");
        for file in &files {
            let sweep = Sweep::read(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
            assert!(!sweep.cases.is_empty(), "{}", file.display());
        }
    }
}
