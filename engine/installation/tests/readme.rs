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

/// The README's Python publisher makes the calls the Python contract module makes
/// (`python/capture/noctiluca_capture/contract.py`, which the example publisher that
/// `the_python_publisher_example_reaches_the_engine` runs and the stereo camera program
/// both use): the same service settings, and slices loaned in points, never bytes.
#[test]
fn the_readme_python_publisher_is_the_tested_example() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let example =
        std::fs::read_to_string(root.join("python/capture/noctiluca_capture/contract.py")).unwrap();
    let begin = readme.find("<!-- stereo-python:begin -->").expect("marker");
    let end = readme.find("<!-- stereo-python:end -->").expect("marker");
    let snippet = &readme[begin..end];
    let squash = |s: &str| s.split_whitespace().collect::<String>();
    let example = squash(&example);
    for call in [
        ".publish_subscribe(iox2.Slice[StereoPoint])",
        ".user_header(StereoFrameHeader)",
        ".max_publishers(4)",
        ".max_subscribers(4)",
        ".subscriber_max_buffer_size(2)",
        ".history_size(1)",
        ".subscriber_max_borrowed_samples(8)",
        ".enable_safe_overflow(True)",
        ".max_nodes(16)",
        ".allocation_strategy(iox2.AllocationStrategy.PowerOfTwo)",
        "sample = publisher.loan_slice_uninit(len(pts))",
        "h = sample.user_header().contents",
        "ctypes.memmove(sample.payload_ptr, pts.ctypes.data, pts.nbytes)",
        "sample.assume_init().send()",
    ] {
        assert!(snippet.contains(call), "the README's snippet lacks {call}");
        assert!(example.contains(&squash(call)), "the example lacks {call}");
    }
    assert!(
        !readme.contains("slice length is in bytes"),
        "slices are loaned in elements"
    );
}
