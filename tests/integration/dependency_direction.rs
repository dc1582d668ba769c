//! The layers of `docs/architecture.md`: the sibling crates depend on `pbvs_core` only (none on
//! another, so each is usable alone); the smoother and calibration on core and the estimators;
//! the application library on the layers below it.

/// The `pbvs_*` dependencies a manifest names, other than the crate itself (a dev-dependency on
/// itself only turns a feature on for its own tests).
fn internal_dependencies(crate_dir: &str) -> Vec<String> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).parent().unwrap();
    let manifest = std::fs::read_to_string(root.join(crate_dir).join("Cargo.toml")).unwrap();
    let own = manifest
        .lines()
        .find_map(|l| l.trim().strip_prefix("name = \""))
        .and_then(|rest| rest.split('"').next())
        .expect("a package name")
        .to_owned();
    manifest
        .lines()
        .map(str::trim)
        .filter(|l| l.starts_with("pbvs_"))
        .map(|l| l.split(['.', ' ', '=']).next().unwrap().to_owned())
        .filter(|d| *d != own)
        .collect()
}

#[test]
fn siblings_depend_on_core_only() {
    for sibling in ["estimators", "control", "plants", "datasets", "imaging"] {
        let internal = internal_dependencies(sibling);
        assert!(!internal.is_empty(), "{sibling} must at least use pbvs_core");
        assert!(internal.iter().all(|d| d == "pbvs_core"), "{sibling} depends on {internal:?}");
    }
    // The batch smoother sits one layer up: it starts from the estimators' per-frame poses.
    assert_eq!(internal_dependencies("smoother"), ["pbvs_core", "pbvs_estimators"]);
    // Calibration likewise: LM PnP gives each log's starting pose (its tests add core's
    // `testing` feature, a second line for the same crate).
    let mut calibrate = internal_dependencies("calibrate");
    calibrate.sort();
    calibrate.dedup();
    assert_eq!(calibrate, ["pbvs_core", "pbvs_estimators"]);
    assert!(internal_dependencies("core").is_empty(), "core depends on no pbvs crate");
    // The wall-clock node: the loop's traits and limits, and the logs' CDR codec.
    assert_eq!(internal_dependencies("serve"), ["pbvs_core", "pbvs_control", "pbvs_datasets"]);
    // The application library uses the layers below and never the binary's crate; the binary,
    // the tests, the benches and the examples sit on top, and nothing depends on the binary.
    let lab = internal_dependencies("lab");
    assert!(!lab.contains(&"pbvs_cli".to_owned()) && lab.contains(&"pbvs_smoother".to_owned()), "{lab:?}");
    for top in ["tests", "benches", "examples", "lab"] {
        assert!(
            !internal_dependencies(top).contains(&"pbvs_cli".to_owned()),
            "{top} depends on the binary's crate"
        );
    }
}
