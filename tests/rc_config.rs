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
    ];
    for (extra, want) in cases {
        let text = format!("{BASE}{extra}\n");
        let err = parse(&text).expect_err(extra);
        assert!(err.contains(want), "{extra}: {err}");
        assert!(!err.contains('\n'), "one line: {err}");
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
    assert_eq!(f.step_limit, 100);
}
