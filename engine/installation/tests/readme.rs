//! The README's key tables are the plugins' schema tables, as `noctiluca effects --keys`
//! prints them: a key added, renamed or re-ranged in code shows up here or fails.

#[test]
fn the_readme_key_tables_are_the_schema_tables() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../README.md");
    let readme = std::fs::read_to_string(&path).expect("README.md");
    let begin = readme
        .find("<!-- keys:begin")
        .expect("a keys:begin marker in the README");
    let start = begin + readme[begin..].find('\n').expect("end of the marker line") + 1;
    let end = readme.find("<!-- keys:end -->").expect("a keys:end marker");
    let generated = noctiluca::key_tables();
    assert!(
        readme[start..end] == generated,
        "README.md's key tables differ from the schema tables; regenerate them with \
         `noctiluca effects --keys`. Expected:\n{generated}"
    );
}

#[test]
fn every_effect_documents_its_keys() {
    for spec in noctiluca::registry().specs() {
        let rows = (spec.keys)();
        assert!(!rows.is_empty(), "effect `{}` documents no keys", spec.name);
        for r in &rows {
            assert!(
                !r.doc.is_empty() && !r.expects.is_empty(),
                "`{}.{}` lacks a description or its allowed values",
                spec.name,
                r.key
            );
        }
    }
}
