//! The load budget is the pattern's own: a worker whose warm-up (its NumPy import) is slow,
//! as on a slow disk or a loaded machine, does not spend it. A process of its own: a
//! stand-in `numpy` first on `PYTHONPATH` delays the import, then hands over the real one.
use std::time::{Duration, Instant};

use noctiluca_python::{HostConfig, HostEvent, PatternHost};

const SLOW_NUMPY: &str = "\
# Makes the import slow, then hands over the real NumPy.
import os, sys, time
time.sleep(1.5)
here = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or '.') != here]
del sys.modules['numpy']
import numpy as _real
sys.modules['numpy'] = _real
";

#[test]
fn a_slow_warm_up_at_start_does_not_count_against_the_load_budget() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("numpy.py"), SLOW_NUMPY).unwrap();
    // SAFETY: the only test of this binary sets it before the interpreter starts, and no
    // other thread reads the environment meanwhile.
    unsafe { std::env::set_var("PYTHONPATH", dir.path()) };
    let pattern = dir.path().join("p.py");
    std::fs::write(
        &pattern,
        "import noctiluca as nl\nimport numpy as np\n\
         pattern = nl.Pattern('after a slow start', brightness=float(np.float32(0.5)))\n",
    )
    .unwrap();
    let config = HostConfig {
        load_budget: Duration::from_millis(500),
        ..HostConfig::default()
    };
    let t0 = Instant::now();
    let (_host, events) = PatternHost::start(&pattern, config);
    let took = t0.elapsed();
    assert!(
        took > Duration::from_millis(1500),
        "the import was slow: {took:?}"
    );
    match events.as_slice() {
        [HostEvent::Activated(spec)] => assert_eq!(spec.name, "after a slow start"),
        other => panic!("{other:?}"),
    }
}
