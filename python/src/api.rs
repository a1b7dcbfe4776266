//! The Python classes of module `noctiluca`: `Pattern`, `Ramp`, `Frame`, `Touch`, `load`.
//!
//! Everything an artist can get wrong is checked here, in Rust, with a message that names
//! the field and the value: the same checks run in `pytest` (the wheel) and in the engine.
use std::ffi::CString;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

use numpy::{PyArray1, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::PyTraverseError;
use pyo3::exceptions::{PyAttributeError, PyTimeoutError, PyTypeError, PyValueError};
use pyo3::gc::PyVisit;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyString, PyTuple};

use crate::params::{self, GlowParams, PARAMS, ParamSpec};
use noctiluca_glow_model::model::{self, GlowUniform};

/// The engine's default hook budget (`glow.hook_budget_ms`), for offline runs.
const DEFAULT_BUDGET_MS: f64 = 20.0;

/// A colour ramp over the light level 0…1.
#[pyclass(name = "Ramp", module = "noctiluca", frozen, from_py_object)]
#[derive(Clone)]
pub struct PyRamp {
    pub ramp: params::Ramp,
}

#[pymethods]
impl PyRamp {
    /// `Ramp([(0.0, "#000010"), (1.0, (0.2, 0.6, 1.0))])`: levels in [0, 1], colours as
    /// `"#rrggbb"` (sRGB) or three linear floats.
    #[new]
    fn new(stops: &Bound<'_, PyAny>) -> PyResult<Self> {
        let mut out = Vec::new();
        for (i, item) in stops.try_iter()?.enumerate() {
            let item = item?;
            let (t, c): (f32, Bound<'_, PyAny>) = item.extract().map_err(|_| {
                PyTypeError::new_err(format!(
                    "Ramp stop {i}: expected (level, colour), got {}",
                    repr(&item)
                ))
            })?;
            let c = colour(&c).map_err(|e| PyValueError::new_err(format!("Ramp stop {i}: {e}")))?;
            out.push((t, c));
        }
        params::Ramp::new(out)
            .map(|ramp| PyRamp { ramp })
            .map_err(|e| PyValueError::new_err(format!("Ramp: {e}")))
    }

    /// The default: Noctiluca's blue (emission peak 472–475 nm), whitening at the peak.
    #[staticmethod]
    fn noctiluca() -> Self {
        PyRamp {
            ramp: params::noctiluca_blue(),
        }
    }

    /// Linear RGB at level `t`.
    fn sample(&self, t: f32) -> (f32, f32, f32) {
        let c = self.ramp.sample(t);
        (c[0], c[1], c[2])
    }

    #[getter]
    fn stops(&self) -> Vec<(f32, (f32, f32, f32))> {
        self.ramp
            .stops()
            .iter()
            .map(|(t, c)| (*t, (c[0], c[1], c[2])))
            .collect()
    }

    fn __repr__(&self) -> String {
        format!("Ramp({:?})", self.stops())
    }
}

/// `"#rrggbb"` or `(r, g, b)` linear floats.
fn colour(c: &Bound<'_, PyAny>) -> Result<[f32; 3], String> {
    if let Ok(s) = c.cast::<PyString>() {
        return params::parse_hex_colour(&s.to_string_lossy());
    }
    match c.extract::<(f32, f32, f32)>() {
        Ok((r, g, b)) => Ok([r, g, b]),
        Err(_) => Err(format!(
            "colour {}: expected \"#rrggbb\" or (r, g, b)",
            repr(c)
        )),
    }
}

fn repr(x: &Bound<'_, PyAny>) -> String {
    x.repr()
        .map(|r| r.to_string_lossy().into_owned())
        .unwrap_or_else(|_| "<unprintable>".into())
}

/// A move to another pattern after `after` seconds, blended over `blend` seconds.
pub struct Transition {
    /// A `Pattern`, or a path (relative to the pattern file) as a `str`.
    pub target: Py<PyAny>,
    pub after: f32,
    pub blend: f32,
}

/// A glow pattern: declarative parameters (evaluated on the GPU, no per-frame Python) and
/// optional hooks.
#[pyclass(name = "Pattern", module = "noctiluca")]
pub struct PyPattern {
    pub name: String,
    pub params: GlowParams,
    pub on_frame: Option<Py<PyAny>>,
    pub on_touch: Option<Py<PyAny>>,
    pub next: Option<Transition>,
    /// The file this pattern was loaded from (set by `load`).
    pub source_file: Option<std::path::PathBuf>,
}

#[pymethods]
impl PyPattern {
    /// The garbage collector's view of a pattern: its hooks (and a transition's target)
    /// refer back to it through their module's globals, a cycle only the collector can
    /// free. Without this every hot reload would keep the old module alive for good.
    fn __traverse__(&self, visit: PyVisit<'_>) -> Result<(), PyTraverseError> {
        visit.call(&self.on_frame)?;
        visit.call(&self.on_touch)?;
        if let Some(t) = &self.next {
            visit.call(&t.target)?;
        }
        Ok(())
    }

    fn __clear__(&mut self) {
        self.on_frame = None;
        self.on_touch = None;
        self.next = None;
    }

    /// `Pattern("name", threshold=0.1, decay=0.2, colour=Ramp(...), ...)`; every keyword is
    /// one of `noctiluca.PARAMETERS`, `colour`, `shear` or `touch`.
    #[new]
    #[pyo3(signature = (name = String::new(), **kwargs))]
    fn new(name: String, kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut p = PyPattern {
            name,
            params: GlowParams::default(),
            on_frame: None,
            on_touch: None,
            next: None,
            source_file: None,
        };
        if let Some(kw) = kwargs {
            for (k, v) in kw.iter() {
                let k: String = k.extract()?;
                p.set(&k, &v)?;
            }
        }
        Ok(p)
    }

    fn __getattr__(&self, py: Python<'_>, name: &str) -> PyResult<Py<PyAny>> {
        if let Some(s) = ParamSpec::find(name) {
            return Ok(s.get(&self.params).into_pyobject(py)?.into_any().unbind());
        }
        match name {
            "colour" | "color" => Ok(Py::new(
                py,
                PyRamp {
                    ramp: self.params.ramp.clone(),
                },
            )?
            .into_any()),
            "shear" => Ok(pyo3::types::PyBool::new(py, self.params.shear)
                .to_owned()
                .into_any()
                .unbind()),
            "touch" => Ok(pyo3::types::PyBool::new(py, self.params.touch)
                .to_owned()
                .into_any()
                .unbind()),
            _ => Err(PyAttributeError::new_err(format!(
                "Pattern has no attribute {name:?} (parameters: {})",
                names()
            ))),
        }
    }

    fn __setattr__(&mut self, name: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
        self.set(name, value)
    }

    #[getter]
    fn get_name(&self) -> String {
        self.name.clone()
    }

    /// Decorator: `@pattern.on_frame` registers `def hook(frame: Frame) -> None`, called
    /// once per frame with the particles as NumPy arrays; it writes `frame.color`.
    fn on_frame(&mut self, py: Python<'_>, hook: Py<PyAny>) -> Py<PyAny> {
        self.on_frame = Some(hook.clone_ref(py));
        hook
    }

    /// Decorator: `@pattern.on_touch` registers `def hook(touch: Touch) -> None`.
    fn on_touch(&mut self, py: Python<'_>, hook: Py<PyAny>) -> Py<PyAny> {
        self.on_touch = Some(hook.clone_ref(py));
        hook
    }

    /// After `after` seconds of this pattern, move to `target` (a `Pattern`, or a file path
    /// relative to this pattern's file), blending the parameters over `blend` seconds.
    #[pyo3(signature = (target, *, after, blend = 2.0))]
    fn then(&mut self, target: &Bound<'_, PyAny>, after: f32, blend: f32) -> PyResult<()> {
        if !(after.is_finite() && after >= 0.0) {
            return Err(PyValueError::new_err(format!(
                "Pattern.then: after = {after}: must be ≥ 0 s"
            )));
        }
        if !(blend.is_finite() && blend >= 0.0) {
            return Err(PyValueError::new_err(format!(
                "Pattern.then: blend = {blend}: must be ≥ 0 s"
            )));
        }
        if !(target.is_instance_of::<PyString>() || target.is_instance_of::<PyPattern>()) {
            return Err(PyTypeError::new_err(format!(
                "Pattern.then: target {}: expected a Pattern or a file path",
                repr(target)
            )));
        }
        self.next = Some(Transition {
            target: target.clone().unbind(),
            after,
            blend,
        });
        Ok(())
    }

    /// Runs this pattern on `frame` as the engine does: `frame.color` is set to the
    /// pattern's declarative colours for `frame.light` (the engine's emission model), then
    /// the frame hook, if any, runs under `budget_ms` (the scene's `glow.hook_budget_ms`)
    /// and what it wrote is checked. A hook that overruns is interrupted, as in the
    /// engine, and raises `TimeoutError`.
    #[pyo3(signature = (frame, *, budget_ms = DEFAULT_BUDGET_MS))]
    fn run_frame(
        &self,
        py: Python<'_>,
        frame: &Bound<'_, PyFrame>,
        budget_ms: f64,
    ) -> PyResult<()> {
        if !(budget_ms.is_finite() && budget_ms > 0.0) {
            return Err(PyValueError::new_err(format!(
                "Pattern.run_frame: budget_ms = {budget_ms}: must be > 0"
            )));
        }
        let colours = {
            let f = frame.borrow();
            let light = checked_array(py, f.light.bind(py), f.count, 1, "Frame.light")?;
            let u = GlowUniform::new(&self.params, f.count, 0, f.time, f.dt);
            let mut c = Vec::with_capacity(3 * f.count);
            for (i, &l) in light.iter().enumerate() {
                c.extend_from_slice(&model::emission(&u, i as u32, l).to_array());
            }
            c
        };
        {
            let mut f = frame.borrow_mut();
            f.color = array2(py, &colours, 3)?.unbind();
        }
        if let Some(h) = &self.on_frame {
            call_within(py, h, frame, Duration::from_secs_f64(budget_ms / 1e3))?;
            let f = frame.borrow();
            checked_colors(py, f.color.bind(py), f.count)?;
        }
        Ok(())
    }

    /// The declarative parameters as a dict.
    #[getter]
    fn parameters<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for s in PARAMS {
            d.set_item(s.name, s.get(&self.params))?;
        }
        d.set_item("shear", self.params.shear)?;
        d.set_item("touch", self.params.touch)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!(
            "Pattern({:?}, threshold={}, decay={}, hooks=[{}{}])",
            self.name,
            self.params.threshold,
            self.params.decay,
            if self.on_frame.is_some() {
                "on_frame "
            } else {
                ""
            },
            if self.on_touch.is_some() {
                "on_touch"
            } else {
                ""
            }
        )
    }
}

impl PyPattern {
    fn set(&mut self, name: &str, value: &Bound<'_, PyAny>) -> PyResult<()> {
        if let Some(s) = ParamSpec::find(name) {
            let v: f64 = if value.is_instance_of::<pyo3::types::PyBool>() {
                return Err(PyTypeError::new_err(format!(
                    "Pattern.{name}: expected a number, got {}",
                    repr(value)
                )));
            } else {
                value.extract().map_err(|_| {
                    PyTypeError::new_err(format!(
                        "Pattern.{name}: expected a number ({}), got {}",
                        s.unit,
                        repr(value)
                    ))
                })?
            };
            return s
                .set(&mut self.params, v)
                .map_err(|e| PyValueError::new_err(format!("Pattern.{e}")));
        }
        match name {
            "name" => {
                self.name = value.extract()?;
                Ok(())
            }
            "colour" | "color" => {
                self.params.ramp = if let Ok(r) = value.cast::<PyRamp>() {
                    r.get().ramp.clone()
                } else if value.is_instance_of::<PyList>() {
                    PyRamp::new(value)?.ramp
                } else {
                    params::Ramp::solid(
                        colour(value)
                            .map_err(|e| PyValueError::new_err(format!("Pattern.colour: {e}")))?,
                    )
                };
                Ok(())
            }
            "shear" | "touch" => {
                let b: bool = value.extract().map_err(|_| {
                    PyTypeError::new_err(format!(
                        "Pattern.{name}: expected True or False, got {}",
                        repr(value)
                    ))
                })?;
                if name == "shear" {
                    self.params.shear = b;
                } else {
                    self.params.touch = b;
                }
                Ok(())
            }
            _ => Err(PyAttributeError::new_err(format!(
                "Pattern has no parameter {name:?} (parameters: {})",
                names()
            ))),
        }
    }
}

/// Calls `hook(frame)` on this thread, interrupting it with a `TimeoutError` (checked by
/// the interpreter between bytecodes) if it runs longer than `limit`, as the engine's
/// worker does.
fn call_within(
    py: Python<'_>,
    hook: &Py<PyAny>,
    frame: &Bound<'_, PyFrame>,
    limit: Duration,
) -> PyResult<()> {
    // SAFETY: attached; this thread's id for PyThreadState_SetAsyncExc.
    let me = unsafe { pyo3::ffi::PyThread_get_thread_ident() };
    // (running, fired): both changed only with the interpreter lock held, so the watchdog
    // cannot interrupt a call that has already returned.
    let state = Arc::new((Mutex::new((true, false)), Condvar::new()));
    let watch = state.clone();
    let watchdog = std::thread::spawn(move || {
        let (lock, cv) = &*watch;
        let g = lock.lock().expect("watchdog");
        let (g, _) = cv.wait_timeout_while(g, limit, |s| s.0).expect("watchdog");
        if !g.0 {
            return;
        }
        drop(g);
        Python::attach(|_| {
            let mut s = lock.lock().expect("watchdog");
            if s.0 {
                s.1 = true;
                // SAFETY: attached; `me` is the calling thread, still inside the hook.
                unsafe {
                    pyo3::ffi::PyThreadState_SetAsyncExc(me as _, pyo3::ffi::PyExc_TimeoutError);
                }
            }
        });
    });
    let result = hook.call1(py, (frame,));
    let fired = {
        let (lock, cv) = &*state;
        let mut s = lock.lock().expect("watchdog");
        s.0 = false;
        cv.notify_all();
        s.1
    };
    // SAFETY: attached; clears an interrupt that arrived after the hook returned.
    unsafe {
        pyo3::ffi::PyThreadState_SetAsyncExc(me as _, std::ptr::null_mut());
    }
    py.detach(|| watchdog.join()).expect("watchdog thread");
    match result {
        Err(e) if fired && e.is_instance_of::<PyTimeoutError>(py) => {
            let over = PyTimeoutError::new_err(format!(
                "the frame hook overran its budget of {} ms and was interrupted",
                limit.as_secs_f64() * 1e3
            ));
            over.set_cause(py, Some(e));
            Err(over)
        }
        r => r.map(|_| ()),
    }
}

fn names() -> String {
    let mut v: Vec<&str> = PARAMS.iter().map(|s| s.name).collect();
    v.extend(["colour", "shear", "touch"]);
    v.join(", ")
}

/// One frame's particle state, indexed by particle id (stable over the run). Arrays are
/// read-only NumPy views except `color`, which the hook writes.
#[pyclass(name = "Frame", module = "noctiluca")]
pub struct PyFrame {
    #[pyo3(get)]
    pub time: f64,
    #[pyo3(get)]
    pub dt: f32,
    #[pyo3(get)]
    pub count: usize,
    /// (N, 3) metres.
    #[pyo3(get)]
    pub position: Py<PyAny>,
    /// (N, 3) m/s.
    #[pyo3(get)]
    pub velocity: Py<PyAny>,
    /// (N,) light level of the declarative model, 0…1.
    #[pyo3(get)]
    pub light: Py<PyAny>,
    /// (N,) remaining light budget, 0…1.
    #[pyo3(get)]
    pub budget: Py<PyAny>,
    /// (N, 3) linear RGB emission; starts as the declarative result.
    pub color: Py<PyAny>,
}

#[pymethods]
impl PyFrame {
    /// A frame for tests: `count` particles; arrays not given are zeros (`budget` ones).
    /// `color` is black until a pattern runs it (`Pattern.run_frame` sets the pattern's
    /// declarative colours first, as the engine does).
    #[new]
    #[pyo3(signature = (count, *, time = 0.0, dt = 1.0 / 60.0, position = None, velocity = None, light = None, budget = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        count: usize,
        time: f64,
        dt: f32,
        position: Option<&Bound<'_, PyAny>>,
        velocity: Option<&Bound<'_, PyAny>>,
        light: Option<&Bound<'_, PyAny>>,
        budget: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let arr = |x: Option<&Bound<'_, PyAny>>, cols: usize, what: &str| -> PyResult<Vec<f32>> {
            match x {
                None => Ok(vec![0.0; count * cols]),
                Some(x) => checked_array(py, x, count, cols, what),
            }
        };
        let b = FrameArrays {
            position: arr(position, 3, "Frame.position")?,
            velocity: arr(velocity, 3, "Frame.velocity")?,
            light: arr(light, 1, "Frame.light")?,
            budget: match budget {
                None => vec![1.0; count],
                Some(x) => checked_array(py, x, count, 1, "Frame.budget")?,
            },
            color: vec![0.0; count * 3],
        };
        PyFrame::from_arrays(py, time, dt, &b)
    }

    #[getter]
    fn get_color(&self, py: Python<'_>) -> Py<PyAny> {
        self.color.clone_ref(py)
    }

    /// Assigning checks the shape at once (the engine checks again after the hook, since
    /// in-place writes bypass this).
    #[setter]
    fn set_color(&mut self, py: Python<'_>, value: &Bound<'_, PyAny>) -> PyResult<()> {
        let v = checked_colors(py, value, self.count)?;
        self.color = array2(py, &v, 3)?.into_any().unbind();
        Ok(())
    }

    fn __repr__(&self) -> String {
        format!("Frame(count={}, time={:.3})", self.count, self.time)
    }
}

/// The flat arrays a [`PyFrame`] is made from and gives back (per particle id).
#[derive(Default, Clone)]
pub struct FrameArrays {
    pub position: Vec<f32>,
    pub velocity: Vec<f32>,
    pub light: Vec<f32>,
    pub budget: Vec<f32>,
    pub color: Vec<f32>,
}

impl FrameArrays {
    pub fn resize(&mut self, n: usize) {
        self.position.resize(3 * n, 0.0);
        self.velocity.resize(3 * n, 0.0);
        self.light.resize(n, 0.0);
        self.budget.resize(n, 0.0);
        self.color.resize(3 * n, 0.0);
    }

    pub fn len(&self) -> usize {
        self.light.len()
    }

    pub fn is_empty(&self) -> bool {
        self.light.is_empty()
    }
}

fn array2<'py>(py: Python<'py>, v: &[f32], cols: usize) -> PyResult<Bound<'py, PyAny>> {
    let a = PyArray1::from_slice(py, v);
    if cols == 1 {
        return Ok(a.into_any());
    }
    Ok(a.reshape([v.len() / cols, cols])?.into_any())
}

fn read_only<'py>(a: Bound<'py, PyAny>) -> PyResult<Py<PyAny>> {
    a.getattr("flags")?.setattr("writeable", false)?;
    Ok(a.unbind())
}

impl PyFrame {
    pub fn from_arrays(py: Python<'_>, time: f64, dt: f32, b: &FrameArrays) -> PyResult<Self> {
        Ok(PyFrame {
            time,
            dt,
            count: b.len(),
            position: read_only(array2(py, &b.position, 3)?)?,
            velocity: read_only(array2(py, &b.velocity, 3)?)?,
            light: read_only(array2(py, &b.light, 1)?)?,
            budget: read_only(array2(py, &b.budget, 1)?)?,
            color: array2(py, &b.color, 3)?.unbind(),
        })
    }
}

/// `x` as a float32 array of shape (n, cols) ((n,) for cols = 1), finite.
fn checked_array(
    py: Python<'_>,
    x: &Bound<'_, PyAny>,
    n: usize,
    cols: usize,
    what: &str,
) -> PyResult<Vec<f32>> {
    let np = py.import("numpy")?;
    let a = np
        .call_method1("ascontiguousarray", (x, "float32"))
        .map_err(|e| {
            PyTypeError::new_err(format!(
                "{what}: expected an array of numbers, got {} ({e})",
                type_name(x)
            ))
        })?;
    let a = a.cast::<numpy::PyArrayDyn<f32>>().map_err(|_| {
        PyTypeError::new_err(format!("{what}: expected an array, got {}", type_name(x)))
    })?;
    let shape = a.shape().to_vec();
    let want: Vec<usize> = if cols == 1 { vec![n] } else { vec![n, cols] };
    if shape != want {
        return Err(PyValueError::new_err(format!(
            "{what}: expected shape {}, got {}",
            shape_str(&want),
            shape_str(&shape)
        )));
    }
    let ro = a.readonly();
    let s = ro.as_slice()?;
    if let Some(i) = s.iter().position(|v| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{what}: value {} at particle {} is not finite",
            s[i],
            i / cols
        )));
    }
    Ok(s.to_vec())
}

/// Checks a hook's colours: shape (n, 3), finite, ≥ 0.
pub fn checked_colors(py: Python<'_>, x: &Bound<'_, PyAny>, n: usize) -> PyResult<Vec<f32>> {
    let v = checked_array(py, x, n, 3, "Frame.color")?;
    if let Some(i) = v.iter().position(|c| *c < 0.0) {
        return Err(PyValueError::new_err(format!(
            "Frame.color: value {} at particle {} is negative (light is ≥ 0)",
            v[i],
            i / 3
        )));
    }
    Ok(v)
}

fn shape_str(s: &[usize]) -> String {
    match s {
        [a] => format!("({a},)"),
        _ => format!(
            "({})",
            s.iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    }
}

fn type_name(x: &Bound<'_, PyAny>) -> String {
    x.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// A touch of the water (camera, prop or script), given to `on_touch` hooks.
#[pyclass(name = "Touch", module = "noctiluca", frozen, get_all)]
pub struct PyTouch {
    /// Metres, tank coordinates.
    pub position: (f32, f32, f32),
    pub radius: f32,
    /// Stimulus in multiples of the threshold.
    pub strength: f32,
    /// `"camera"`, `"prop"` or `"script"`.
    pub source: String,
    pub time: f64,
}

#[pymethods]
impl PyTouch {
    #[new]
    #[pyo3(signature = (position, *, radius = 0.05, strength = 1.0, source = "script".to_string(), time = 0.0))]
    fn new(
        position: (f32, f32, f32),
        radius: f32,
        strength: f32,
        source: String,
        time: f64,
    ) -> Self {
        PyTouch {
            position,
            radius,
            strength,
            source,
            time,
        }
    }

    fn __repr__(&self) -> String {
        format!(
            "Touch(position={:?}, radius={}, strength={}, source={:?})",
            self.position, self.radius, self.strength, self.source
        )
    }
}

static LOADS: AtomicU64 = AtomicU64::new(0);

/// Runs the pattern file at `path` in a fresh module and returns its `pattern`.
pub fn load_pattern<'py>(py: Python<'py>, path: &Path) -> PyResult<Bound<'py, PyPattern>> {
    let source = std::fs::read_to_string(path).map_err(|e| {
        pyo3::exceptions::PyOSError::new_err(format!("{}: cannot read: {e}", path.display()))
    })?;
    load_source(py, &source, path)
}

/// As [`load_pattern`], for `source` already read from `path`.
pub fn load_source<'py>(
    py: Python<'py>,
    source: &str,
    path: &Path,
) -> PyResult<Bound<'py, PyPattern>> {
    let code = CString::new(source).map_err(|_| {
        PyValueError::new_err(format!("{}: the file contains a NUL byte", path.display()))
    })?;
    let file = CString::new(path.display().to_string()).unwrap_or_else(|_| c"<pattern>".into());
    // A fresh module each load: a reload never sees the previous version's globals.
    let n = LOADS.fetch_add(1, Ordering::Relaxed);
    let name = CString::new(format!("noctiluca_pattern_{n}")).expect("no NUL");
    if let Some(dir) = path.parent().and_then(|d| d.to_str()) {
        // Helper modules next to the pattern file can be imported.
        let sys_path = py.import("sys")?.getattr("path")?.cast_into::<PyList>()?;
        if !sys_path.contains(dir)? {
            sys_path.insert(0, dir)?;
        }
    }
    let module = PyModule::from_code(py, &code, &file, &name)?;
    // `from_code` registers the module in `sys.modules`, where every reload of a running
    // installation would stay for good; it lives as long as its pattern instead (the
    // pattern's functions hold its globals).
    py.import("sys")?
        .getattr("modules")?
        .call_method1("pop", (name.to_string_lossy().as_ref(), py.None()))?;
    let p = module.getattr("pattern").map_err(|_| {
        PyAttributeError::new_err(format!(
            "{}: defines no `pattern` (write `pattern = noctiluca.Pattern(...)` at module level)",
            path.display()
        ))
    })?;
    let p = p.cast_into::<PyPattern>().map_err(|e| {
        PyTypeError::new_err(format!(
            "{}: `pattern` is a {}, expected a noctiluca.Pattern",
            path.display(),
            type_name(e.into_inner().as_any())
        ))
    })?;
    p.borrow_mut().source_file = Some(path.to_path_buf());
    Ok(p)
}

/// `noctiluca.load(path)`: the pattern a file defines, as the engine loads it.
#[pyfunction]
#[pyo3(name = "load")]
pub fn py_load<'py>(py: Python<'py>, path: std::path::PathBuf) -> PyResult<Bound<'py, PyPattern>> {
    load_pattern(py, &path)
}

/// `{name: (unit, min, max, default, doc)}` for every numeric parameter.
pub fn parameter_table<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for s in PARAMS {
        let t = PyTuple::new(
            py,
            [
                s.unit.into_pyobject(py)?.into_any(),
                s.min.into_pyobject(py)?.into_any(),
                s.max.into_pyobject(py)?.into_any(),
                s.default.into_pyobject(py)?.into_any(),
                s.doc.into_pyobject(py)?.into_any(),
            ],
        )?;
        d.set_item(s.name, t)?;
    }
    Ok(d)
}
