//! `datasets/schemas/*.json` are the JSON Schemas the writer embeds, as files for other tools
//! (`datasets/interop/csv_to_log.py` loads them). `PBVS_BLESS=1 cargo test` rewrites them.

use pbvs_datasets::{schema::json_schema, topics};

#[test]
fn schema_files_match_what_the_writer_embeds() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("schemas");
    let mut names: Vec<&str> = topics::ALL.iter().map(|(_, s)| *s).collect();
    names.sort_unstable();
    names.dedup();
    for name in names {
        let schema = json_schema(name).expect("every topic's schema exists");
        let path = dir.join(format!("{name}.json"));
        if std::env::var_os("PBVS_BLESS").is_some() {
            std::fs::write(&path, &schema).unwrap();
        }
        let file = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(file, schema, "{} is stale: run PBVS_BLESS=1 cargo test -p pbvs_datasets", path.display());
    }
}
