//! Config files: every shipped config loads; bad values give one-line errors.

use std::path::Path;

use deepga::rc::config::{AgentFile, ExperimentConfig};

fn parse(text: &str) -> Result<ExperimentConfig, String> {
    let c = ExperimentConfig::from_toml(text, Path::new("configs/rc_task/x.toml"))
        .map_err(|e| e.to_string())?;
    c.validate().map_err(|e| e.to_string())?;
    Ok(c)
}

const BASE: &str = r#"
name = "t"
[agent]
dn = "object"
sm = "static"
movement = "static"
evolve = ["dn"]
"#;

#[test]
fn every_shipped_config_loads_and_builds_its_template() {
    let mut n = 0;
    for e in std::fs::read_dir("configs/rc_task").unwrap() {
        let p = e.unwrap().path();
        let deep_ga = p
            .file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with("deep_ga_"));
        if p.extension().is_some_and(|x| x == "toml") && !deep_ga {
            let c = ExperimentConfig::load(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            let t = c
                .template()
                .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            assert!(t.genome_len() > 0);
            n += 1;
        }
    }
    assert!(
        n >= 11,
        "static_sm, convnet_sm and the ten Table 6.2 configs: found {n}"
    );
}

#[test]
fn out_of_range_values_are_one_line_errors_naming_the_key() {
    let cases = [
        ("[ga]\npopulation = 1", "ga.population = 1 is out of range"),
        ("[ga]\nelite_fraction = 1.5", "ga.elite_fraction = 1.5"),
        (
            "[ga]\nmutation_probability = -0.1",
            "ga.mutation_probability",
        ),
        ("[ga]\nmutation_std = 0.0", "ga.mutation_std"),
        ("[ga]\ntarget_fitness = 5.0", "ga.target_fitness"),
        ("[ga]\nruns = 0", "ga.runs = 0"),
        ("[world]\nstep_limit = 0", "world.step_limit = 0"),
        ("[robustness]\nworlds = 20000", "robustness.worlds = 20000"),
        ("[ga]\nconfirm_runs = 1000000", "ga.confirm_runs = 1000000"),
    ];
    for (extra, want) in cases {
        let text = format!("{BASE}{extra}\n");
        let err = parse(&text).expect_err(extra);
        assert!(err.contains(want), "{extra}: {err}");
        assert!(!err.contains('\n'), "one line: {err}");
    }
}

#[test]
fn the_options_beyond_the_spec_default_to_the_spec_and_parse() {
    use deepga::rc::agents::CnnStart;
    use deepga::rc::ga::{Crossover, ParentSelection};
    let c = parse(BASE).unwrap();
    assert_eq!(c.ga.confirm_runs, 0);
    assert_eq!(c.ga.crossover, Crossover::SinglePoint);
    assert_eq!(c.ga.parent_selection, ParentSelection::Population);
    assert_eq!(c.agent.cnn_start, CnnStart::Zero);
    assert_eq!(c.world.step_limit, 100, "the spec's default");
    let authors = BASE.replace(
        "movement = \"static\"",
        "movement = \"static\"\ncnn_start = \"previous\"",
    )
        + "[ga]\nconfirm_runs = 50\ncrossover = \"reversed\"\nparent_selection = \"top_half\"\n";
    let c = parse(&authors).unwrap();
    assert_eq!(c.ga.confirm_runs, 50);
    assert_eq!(c.ga.crossover, Crossover::Reversed);
    assert_eq!(c.ga.parent_selection, ParentSelection::TopHalf);
    assert_eq!(c.agent.cnn_start, CnnStart::Previous);
    assert_eq!(c.settings().cnn_start, CnnStart::Previous);
    let err = parse(&format!("{BASE}[ga]\ncrossover = \"uniform\"\n")).unwrap_err();
    assert!(err.contains("uniform"), "{err}");
}

#[test]
fn the_thesis_configs_use_the_authors_step_limit() {
    for f in [
        "static_sm.toml",
        "convnet_sm.toml",
        "t62_01_object_static_static.toml",
    ] {
        let c = ExperimentConfig::load(&Path::new("configs/rc_task").join(f)).unwrap();
        assert_eq!(c.world.step_limit, 200, "{f}");
        assert_eq!(c.ga.confirm_runs, 0, "{f}: the spec's stop rule");
    }
}

#[test]
fn unknown_keys_and_impossible_evolve_lists_are_rejected() {
    let err = parse(&format!("{BASE}[ga]\npopulaton = 100\n")).unwrap_err();
    assert!(err.contains("popula"), "{err}");
    let err = parse(&BASE.replace("evolve = [\"dn\"]", "evolve = [\"sm\"]")).unwrap_err();
    assert!(err.contains("agent.evolve"), "{err}");
    let err = parse(&BASE.replace("evolve = [\"dn\"]", "evolve = []")).unwrap_err();
    assert!(err.contains("empty"), "{err}");
    let cnn = BASE
        .replace("sm = \"static\"", "sm = \"cnn\"")
        .replace("evolve = [\"dn\"]", "evolve = [\"sm\"]");
    let err = parse(&cnn).unwrap_err();
    assert!(err.contains("pre_evolved"), "{err}");
    let err = parse(&BASE.replace("dn = \"object\"", "dn = \"pixels\"")).unwrap_err();
    assert!(
        err.contains("pixels") || err.contains("unknown variant"),
        "{err}"
    );
}

#[test]
fn the_shipped_pre_evolved_dn_is_an_object_dn_genome() {
    let f = AgentFile::load(Path::new("configs/rc_task/pre_evolved_dn.json")).unwrap();
    assert!(matches!(
        f.agent.dn,
        deepga::rc::agents::DnParams::Object { .. }
    ));
    assert_eq!(f.step_limit, 200);
}

#[test]
fn a_version_1_genome_file_is_converted_to_the_same_network() {
    use deepga::rc::agents::{DnParams, ModularAgent};
    let v2 = AgentFile::load(Path::new("configs/rc_task/pre_evolved_dn.json")).unwrap();
    assert_eq!(v2.version, 2);
    let DnParams::Object { weights } = &v2.agent.dn else {
        panic!("an object DN");
    };
    // Write the same DN in the version-1 layout: W1[hidden][input], W2[output][hidden].
    let mut old = vec![0.0f32; 44];
    for i in 0..6 {
        for h in 0..4 {
            old[h * 6 + i] = weights[i * 4 + h];
        }
    }
    for h in 0..4 {
        for o in 0..5 {
            old[24 + o * 4 + h] = weights[24 + h * 5 + o];
        }
    }
    let mut v1 = v2.clone();
    v1.version = 1;
    v1.agent.dn = DnParams::Object { weights: old };
    let dir = std::env::temp_dir().join(format!("rc_config_v1_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("v1.json");
    std::fs::write(&path, serde_json::to_string(&v1).unwrap()).unwrap();
    let loaded = AgentFile::load(&path).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    assert_eq!(loaded.version, 2);
    assert_eq!(loaded.agent, v2.agent);
    let a = ModularAgent::new(&loaded.agent).unwrap();
    let b = ModularAgent::new(&v2.agent).unwrap();
    assert_eq!(a.table(), b.table());
    // Unknown versions are refused.
    let mut v3 = v2.clone();
    v3.version = 3;
    let path = std::env::temp_dir().join(format!("rc_config_v3_{}.json", std::process::id()));
    std::fs::write(&path, serde_json::to_string(&v3).unwrap()).unwrap();
    let err = AgentFile::load(&path).unwrap_err().to_string();
    std::fs::remove_file(&path).unwrap();
    assert!(err.contains("version 1 or 2"), "{err}");
}
