//! The Python binding of tspvol-core: converts arrays, releases the GIL around long work (and
//! lets Ctrl-C stop it: `interruptible`), maps errors (in `errors.rs`, nowhere else). The API
//! people call lives in `python/tspvol`.

mod errors;

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use numpy::{IntoPyArray, PyArrayMethods, PyReadonlyArray2, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict};

use tspvol_core::brick::{BrickSource, Layout};
use tspvol_core::render::{
    Camera, Frame, FrameStats, Mode, PartialImage, Projection, Quality, RenderSettings, Renderer, Scale, Shading,
    TransferFunction,
};
use tspvol_core::store::parts::{PartsBuild, StepWriter};
use tspvol_core::store::{self, Location, ObjectStore, StoreWriter};
use tspvol_core::tsp::build::{BuildOptions, LeafStats, MemoryWriter};
use tspvol_core::tsp::colour::ColourErrors;
use tspvol_core::tsp::{Metric, Tree, ViewOrder};
use tspvol_core::volume::Grid;
use tspvol_core::Cancel;

use errors::to_py;

/// How often a thread waiting on long work looks for a signal (Ctrl-C).
const SIGNAL_POLL: Duration = Duration::from_millis(50);

/// Runs `work` (which reads `cancel`) without the GIL. On Python's main thread, the only one
/// that runs signal handlers, the work goes to a thread of rayon's global pool while this
/// thread waits for it and every `SIGNAL_POLL` takes the GIL to run the handlers. When a
/// handler raises (Ctrl-C: KeyboardInterrupt), `cancel` is set, the work is waited for (it
/// stops within one unit: see `tspvol_core::cancel`) and the handler's exception is returned.
/// Without it, a signal would wait until the work returned by itself. On any other thread
/// (a viewer's workers, Dask's) no handler can run, and the work runs on the caller's thread.
/// (A thread spawned per call cost 30 us, a fifth of a frame that the cache holds.)
fn interruptible<T: Send>(
    py: Python<'_>,
    cancel: &Cancel,
    work: impl FnOnce() -> tspvol_core::Result<T> + Send,
) -> PyResult<T> {
    interruptible_in(py, None, cancel, work)
}

/// `interruptible` for work whose success cannot be taken back (a store put in place: what is
/// left after that is removing the store it replaced). A signal that comes too late to stop it
/// gives way to its result: the build is done, and says so, rather than raising with the new
/// store in place.
fn interruptible_to_the_end<T: Send>(
    py: Python<'_>,
    cancel: &Cancel,
    work: impl FnOnce() -> tspvol_core::Result<T> + Send,
) -> PyResult<T> {
    if !on_main_thread(py)? {
        return py.detach(work).map_err(to_py);
    }
    let outcome = py.detach(|| rayon::in_place_scope(|scope| hand_over(scope, cancel, work, true)))?;
    outcome.map_err(to_py)
}

/// `interruptible` whose work, on the main thread, goes to `pool` (a renderer's own: the work
/// then runs in it without a second hand-over) or, for None, to rayon's global pool.
fn interruptible_in<T: Send>(
    py: Python<'_>,
    pool: Option<&rayon::ThreadPool>,
    cancel: &Cancel,
    work: impl FnOnce() -> tspvol_core::Result<T> + Send,
) -> PyResult<T> {
    if !on_main_thread(py)? {
        return py.detach(work).map_err(to_py);
    }
    let outcome = py.detach(|| match pool {
        Some(pool) => pool.in_place_scope(|scope| hand_over(scope, cancel, work, false)),
        None => rayon::in_place_scope(|scope| hand_over(scope, cancel, work, false)),
    })?;
    outcome.map_err(to_py)
}

/// Spawns `work` in `scope` and waits for it, running the signal handlers every `SIGNAL_POLL`
/// (`interruptible`); with `keep_done`, work that succeeds all the same returns its result.
fn hand_over<'s, T: Send + 's>(
    scope: &rayon::Scope<'s>,
    cancel: &Cancel,
    work: impl FnOnce() -> tspvol_core::Result<T> + Send + 's,
    keep_done: bool,
) -> PyResult<tspvol_core::Result<T>> {
    let (done, finished) = mpsc::channel();
    scope.spawn(move |_| {
        let _ = done.send(work());
    });
    loop {
        match finished.recv_timeout(SIGNAL_POLL) {
            Ok(Ok(done)) if keep_done => {
                // A signal since the last poll came too late to stop the work: it is dropped
                // here rather than raised on return.
                let _ = Python::attach(|py| py.check_signals());
                return Ok(Ok(done));
            }
            Ok(result) => return Ok(result),
            Err(RecvTimeoutError::Timeout) => {
                if let Err(signal) = Python::attach(|py| py.check_signals()) {
                    cancel.set();
                    // The work's own result (an error, or what it finished before it saw the
                    // token) gives way to the signal's exception, unless it is kept.
                    return match finished.recv() {
                        Ok(Ok(done)) if keep_done => Ok(Ok(done)),
                        _ => Err(signal),
                    };
                }
            }
            // The work panicked: the scope raises its panic on return.
            Err(RecvTimeoutError::Disconnected) => return Ok(Err(tspvol_core::Error::Interrupted)),
        }
    }
}

/// Whether this is Python's main thread (asked each time: a fork from another thread makes
/// that thread the child's main thread).
fn on_main_thread(py: Python<'_>) -> PyResult<bool> {
    let threading = py.import("threading")?;
    let main = threading.call_method0("main_thread")?.getattr("ident")?;
    threading.call_method0("get_ident")?.eq(main)
}

/// A built tree and the source of its voxels.
#[pyclass(frozen, module = "tspvol._core")]
struct CoreTree {
    tree: Arc<Tree>,
    source: Arc<dyn BrickSource>,
}

/// The core's (done, total) progress calls, forwarded to a Python callable about 200 times
/// per pass.
fn progress_callback(callback: Option<Py<PyAny>>) -> impl Fn(usize, usize) + Sync {
    move |done: usize, total: usize| {
        if let Some(cb) = &callback {
            if done % (total / 200).max(1) == 0 || done == total {
                Python::attach(|py| {
                    let _ = cb.call1(py, (done, total));
                });
            }
        }
    }
}

#[pymethods]
impl CoreTree {
    /// Opens a store; returns the tree and the store's metadata as JSON text.
    #[staticmethod]
    fn open(py: Python<'_>, path: std::path::PathBuf) -> PyResult<(CoreTree, String)> {
        let (tree, source, meta) = py.detach(|| store::open(&path)).map_err(to_py)?;
        Ok((CoreTree { tree: Arc::new(tree), source: Arc::new(source) }, meta.to_string()))
    }

    /// Opens a store at a folder or in an object store (see `LocationArg`).
    #[staticmethod]
    fn open_at(py: Python<'_>, location: LocationArg) -> PyResult<(CoreTree, String)> {
        let location = location.location();
        let (tree, source, meta) = py.detach(|| store::open_at(&location)).map_err(to_py)?;
        Ok((CoreTree { tree: Arc::new(tree), source: Arc::new(source) }, meta.to_string()))
    }

    /// The voxels of step t, (nz, ny, nx) float32, read through the tree's brick source.
    fn read_step<'py>(&self, py: Python<'py>, t: i64) -> PyResult<Bound<'py, PyAny>> {
        let step = tspvol_core::tsp::traverse::check_step(&self.tree, t).map_err(to_py)?;
        let values = py.detach(|| self.source.step(step)).map_err(to_py)?;
        let [nx, ny, nz] = self.tree.grid.dims;
        Ok(values.into_pyarray(py).reshape([nz, ny, nx])?.into_any())
    }

    /// The padded brick of leaf `leaf` at step t, (z, y, x) float32, laid out as
    /// `brick_layout` says.
    fn read_brick<'py>(&self, py: Python<'py>, leaf: i64, t: i64) -> PyResult<Bound<'py, PyAny>> {
        let step = tspvol_core::tsp::traverse::check_step(&self.tree, t).map_err(to_py)?;
        let leaf = usize::try_from(leaf)
            .map_err(|_| to_py(tspvol_core::Error::parameter("leaf", format!("must be >= 0, got {leaf}"))))?;
        self.source.layout().leaf(leaf).map_err(to_py)?;
        let (brick, _) = py.detach(|| self.source.brick(leaf, step)).map_err(to_py)?;
        let [px, py_, pz] = brick.dims;
        Ok(brick.data.into_pyarray(py).reshape([pz, py_, px])?.into_any())
    }

    /// Where each leaf's brick sits, one row per leaf: its own voxels `x0, x1, y0, y1, z0, z1`
    /// (end exclusive) and `ox, oy, oz`, the index of its first own voxel inside the brick.
    fn brick_layout<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let layout = self.source.layout();
        let d = PyDict::new(py);
        let col = |f: &dyn Fn(&tspvol_core::brick::LeafBox) -> i64| layout.leaves.iter().map(f).collect::<Vec<i64>>();
        for (name, axis) in [("x", 0), ("y", 1), ("z", 2)] {
            d.set_item(format!("{name}0"), col(&|b| b.lo[axis] as i64).into_pyarray(py))?;
            d.set_item(format!("{name}1"), col(&|b| b.hi[axis] as i64).into_pyarray(py))?;
            d.set_item(format!("o{name}"), col(&|_| Layout::OWN_OFFSET[axis] as i64).into_pyarray(py))?;
        }
        Ok(d)
    }

    /// (T, nz, ny, nx)
    #[getter]
    fn shape(&self) -> (usize, usize, usize, usize) {
        let [nx, ny, nz] = self.tree.grid.dims;
        (self.tree.steps, nz, ny, nx)
    }

    #[getter]
    fn brick(&self) -> usize {
        self.tree.brick
    }

    #[getter]
    fn metric(&self) -> &'static str {
        self.tree.metric.name()
    }

    #[getter]
    fn spacing(&self) -> (f64, f64, f64) {
        let s = self.tree.grid.spacing;
        (s[0], s[1], s[2])
    }

    #[getter]
    fn origin(&self) -> (f64, f64, f64) {
        let o = self.tree.grid.origin;
        (o[0], o[1], o[2])
    }

    #[getter]
    fn value_range(&self) -> (f32, f32) {
        (self.tree.value_range[0], self.tree.value_range[1])
    }

    /// The grid's box in world units: first and last voxel centres.
    #[getter]
    fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        self.tree.grid.world_box()
    }

    /// Length of the box's diagonal in world units (at least one voxel step).
    #[getter]
    fn diagonal(&self) -> f64 {
        self.tree.grid.diagonal()
    }

    /// Bytes of the tree's own tables (not the voxels).
    #[getter]
    fn nbytes(&self) -> usize {
        self.tree.bytes()
    }

    /// Bytes of the value summaries (0 for a version 1 store).
    #[getter]
    fn summary_nbytes(&self) -> usize {
        self.tree.summary.as_ref().map_or(0, |s| s.bytes())
    }

    fn nodes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let nodes = &self.tree.octree.nodes;
        let d = PyDict::new(py);
        let col = |f: &dyn Fn(&tspvol_core::tsp::Node) -> i64| nodes.iter().map(f).collect::<Vec<i64>>();
        d.set_item("node", (0..nodes.len() as i64).collect::<Vec<_>>().into_pyarray(py))?;
        d.set_item("parent", col(&|n| n.parent as i64).into_pyarray(py))?;
        d.set_item("leaf", nodes.iter().map(|n| n.is_leaf()).collect::<Vec<bool>>().into_pyarray(py))?;
        for (name, axis, hi) in
            [("x0", 0, false), ("x1", 0, true), ("y0", 1, false), ("y1", 1, true), ("z0", 2, false), ("z1", 2, true)]
        {
            d.set_item(name, col(&|n| if hi { n.hi[axis] } else { n.lo[axis] } as i64).into_pyarray(py))?;
        }
        Ok(d)
    }

    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let tree = &self.tree;
        let spans = tree.time.len();
        let rows = tree.stats.len();
        let d = PyDict::new(py);
        d.set_item("node", (0..rows).map(|i| (i / spans) as i64).collect::<Vec<_>>().into_pyarray(py))?;
        d.set_item("a", (0..rows).map(|i| tree.time.span(i % spans).a as i64).collect::<Vec<_>>().into_pyarray(py))?;
        d.set_item("b", (0..rows).map(|i| tree.time.span(i % spans).b as i64).collect::<Vec<_>>().into_pyarray(py))?;
        let col = |f: &dyn Fn(&tspvol_core::tsp::SpanStats) -> f64| tree.stats.iter().map(f).collect::<Vec<f64>>();
        d.set_item("mean", col(&|s| s.mean).into_pyarray(py))?;
        d.set_item("spatial_error", col(&|s| s.spatial_error).into_pyarray(py))?;
        d.set_item("temporal_error", col(&|s| s.temporal_error).into_pyarray(py))?;
        d.set_item("min", col(&|s| s.min).into_pyarray(py))?;
        d.set_item("max", col(&|s| s.max).into_pyarray(py))?;
        Ok(d)
    }

    /// Selection at step t; `camera` orders children front to back (None: ascending ids). With
    /// a transfer function the tolerances are compared with colour errors (for samples
    /// `step` voxel lengths apart), else with the build's statistics.
    #[pyo3(signature = (t, spatial_tol, temporal_tol, camera=None, transfer_function=None, step=0.5))]
    #[allow(clippy::too_many_arguments)]
    fn select<'py>(
        &self,
        py: Python<'py>,
        t: i64,
        spatial_tol: f64,
        temporal_tol: f64,
        camera: Option<CameraArg>,
        transfer_function: Option<TransferArg<'py>>,
        step: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let tree = &self.tree;
        let t = tspvol_core::tsp::traverse::check_step(tree, t).map_err(to_py)?;
        let order = match camera {
            None => ViewOrder::Ids,
            Some(c) => tspvol_core::render::View::new(&c.camera(), &tree.grid, 1, 1).map_err(to_py)?.order(),
        };
        let items = match transfer_function {
            None => tree.select(t, spatial_tol, temporal_tol, order),
            Some(tf) => colour_errors(tree, &tf, step)
                .and_then(|errors| py.detach(|| tree.select_by(t, spatial_tol, temporal_tol, order, &errors))),
        }
        .map_err(to_py)?;
        let d = PyDict::new(py);
        d.set_item("node", items.iter().map(|i| i.node as i64).collect::<Vec<_>>().into_pyarray(py))?;
        d.set_item("a", items.iter().map(|i| i.a as i64).collect::<Vec<_>>().into_pyarray(py))?;
        d.set_item("b", items.iter().map(|i| i.b as i64).collect::<Vec<_>>().into_pyarray(py))?;
        d.set_item("kind", items.iter().map(|i| i.kind as i64).collect::<Vec<_>>().into_pyarray(py))?;
        Ok(d)
    }

    /// The colour errors of every (node, span) under a transfer function for samples `step`
    /// voxel lengths apart: `spatial` and `temporal`, (rows, 4) RMS premultiplied RGBA per unit
    /// length, rows as in `stats`.
    fn colour_stats<'py>(
        &self,
        py: Python<'py>,
        transfer_function: TransferArg<'py>,
        step: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        use rayon::prelude::*;
        let tree = &self.tree;
        let errors = colour_errors(tree, &transfer_function, step).map_err(to_py)?;
        let spans = tree.time.len();
        let (spatial, temporal): (Vec<[f64; 4]>, Vec<[f64; 4]>) = py.detach(|| {
            (0..tree.stats.len())
                .into_par_iter()
                .map(|i| {
                    let root = |e: [f64; 4]| e.map(f64::sqrt);
                    (root(errors.spatial(i / spans, i % spans)), root(errors.temporal(i / spans, i % spans)))
                })
                .unzip()
        });
        let d = PyDict::new(py);
        let rows = tree.stats.len();
        for (name, values) in [("spatial", spatial), ("temporal", temporal)] {
            let flat: Vec<f64> = values.into_iter().flatten().collect();
            d.set_item(name, flat.into_pyarray(py).reshape([rows, 4])?)?;
        }
        Ok(d)
    }

    /// The value summaries (`tsp::summary`) as arrays: `bins`, `levels`; `level`, `first`
    /// (leaves, spans); `counts` (leaves, spans, bins + 1); `deviation` (leaves, inner spans,
    /// bins + 1, 2); `lines` (leaves, spans, 6); `leaf_node` (the node of each leaf). A version 1
    /// store has none (an error
    /// that says to rebuild it).
    fn summaries<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        use tspvol_core::tsp::summary::{inner_spans, Place, LEVELS};
        let tree = &self.tree;
        tspvol_core::tsp::colour::check_summaries(tree, "summaries").map_err(to_py)?;
        let Some(s) = &tree.summary else { return Ok(None) };
        let (leaves, spans, w) = (tree.octree.leaves.len(), tree.time.len(), s.bins + 1);
        let places: Vec<Place> = s.place.iter().map(|&p| Place::unpack(p)).collect();
        let d = PyDict::new(py);
        d.set_item("bins", s.bins)?;
        d.set_item("levels", LEVELS)?;
        d.set_item("leaf_node", tree.octree.leaves.iter().map(|&n| n as i64).collect::<Vec<_>>().into_pyarray(py))?;
        let level: Vec<i64> = places.iter().map(|p| p.level as i64).collect();
        let first: Vec<i64> = places.iter().map(|p| p.first as i64).collect();
        d.set_item("level", level.into_pyarray(py).reshape([leaves, spans])?)?;
        d.set_item("first", first.into_pyarray(py).reshape([leaves, spans])?)?;
        d.set_item("counts", s.counts.clone().into_pyarray(py).reshape([leaves, spans, w])?)?;
        let rows = inner_spans(&tree.time).1;
        d.set_item("deviation", s.deviation.clone().into_pyarray(py).reshape([leaves, rows, w, 2])?)?;
        d.set_item(
            "lines",
            s.lines.clone().into_pyarray(py).reshape([leaves, spans, tspvol_core::tsp::summary::LINES])?,
        )?;
        Ok(Some(d))
    }

    /// The orbit camera of DESIGN.md as (position, look_at, up).
    #[pyo3(signature = (azimuth, elevation, zoom, fov=None))]
    fn orbit(
        &self,
        azimuth: f64,
        elevation: f64,
        zoom: f64,
        fov: Option<f64>,
    ) -> PyResult<([f64; 3], [f64; 3], [f64; 3], Option<f64>)> {
        let c = Camera::orbit(&self.tree.grid, azimuth, elevation, zoom, fov).map_err(to_py)?;
        let height = match c.projection {
            Projection::Orthographic { height } => height,
            Projection::Perspective { .. } => None,
        };
        Ok((c.position, c.look_at, c.up, height))
    }
}

/// The colour errors of `tree` under the transfer function `transfer` for samples `step` voxel
/// lengths apart.
fn colour_errors(tree: &Arc<Tree>, transfer: &TransferArg<'_>, step: f64) -> tspvol_core::Result<ColourErrors> {
    tspvol_core::render::quality::colour_errors(tree, &transfer.transfer()?, step, "error")
}

/// A build in progress: its bricks go to memory or to a store. (One per build: the size of
/// the store variant does not matter.)
#[allow(clippy::large_enum_variant)]
enum Writer {
    Memory(MemoryWriter),
    Store(StoreWriter),
}

impl Writer {
    fn grid(&self) -> &Grid {
        match self {
            Writer::Memory(w) => w.grid(),
            Writer::Store(w) => w.grid(),
        }
    }

    fn write_step(&mut self, t: usize, values: &[f32]) -> tspvol_core::Result<()> {
        match self {
            Writer::Memory(w) => w.write_step(t, values),
            Writer::Store(w) => w.write_step(t, values),
        }
    }
}

/// Builds a tree step by step, into memory (`path` None) or into a store at `path` (written
/// atomically: see `docs/store.md`); `finish` computes the statistics and returns the tree.
#[pyclass(module = "tspvol._core")]
struct CoreTreeWriter {
    writer: Option<Writer>,
    /// Set by Ctrl-C during `write_step` or `finish`: the build stops (`build` then aborts it).
    cancel: Cancel,
}

impl CoreTreeWriter {
    fn writer(&mut self) -> PyResult<&mut Writer> {
        self.writer.as_mut().ok_or_else(finished)
    }
}

fn finished() -> PyErr {
    to_py(tspvol_core::Error::parameter("tree writer", "the build is finished or aborted; start another"))
}

#[pymethods]
impl CoreTreeWriter {
    /// `shape` is (T, nz, ny, nx).
    #[new]
    fn new(
        py: Python<'_>,
        path: Option<LocationArg>,
        shape: (usize, usize, usize, usize),
        brick: usize,
        metric: &str,
        spacing: [f64; 3],
        origin: [f64; 3],
    ) -> PyResult<Self> {
        let (grid, steps, options) = series(shape, brick, metric, spacing, origin)?;
        let target = path.map(|p| p.location());
        let writer = py
            .detach(|| match target {
                None => MemoryWriter::new(grid, steps, options).map(Writer::Memory),
                Some(target) => StoreWriter::create_at(&target, grid, steps, options).map(Writer::Store),
            })
            .map_err(to_py)?;
        let cancel = Cancel::new();
        let writer = match writer {
            Writer::Memory(mut w) => {
                w.set_cancel(cancel.clone());
                Writer::Memory(w)
            }
            Writer::Store(mut w) => {
                w.set_cancel(cancel.clone());
                Writer::Store(w)
            }
        };
        Ok(CoreTreeWriter { writer: Some(writer), cancel })
    }

    /// Writes step t from a C-contiguous float32 (nz, ny, nx) array.
    fn write_step(&mut self, py: Python<'_>, t: usize, values: PyReadonlyArrayDyn<'_, f32>) -> PyResult<()> {
        let cancel = self.cancel.clone();
        let writer = self.writer()?;
        let shape = values.shape();
        let [nx, ny, nz] = writer.grid().dims;
        if shape != [nz, ny, nx] {
            return Err(to_py(tspvol_core::Error::Shape(format!(
                "step {t} has shape {shape:?}, the series has (nz, ny, nx) = ({nz}, {ny}, {nx})"
            ))));
        }
        let data = values.as_slice().map_err(|e| {
            to_py(tspvol_core::Error::parameter("step", format!("{t} is not a C-contiguous float32 array: {e}")))
        })?;
        interruptible(py, &cancel, || writer.write_step(t, data))
    }

    /// Computes the statistics; a store also gets its tables and its metadata (the JSON object
    /// text `attributes` merged in) and moves into place. Returns the tree and the store's
    /// metadata as JSON text (`{}` in memory).
    #[pyo3(signature = (attributes, progress=None))]
    fn finish(
        &mut self,
        py: Python<'_>,
        attributes: &str,
        progress: Option<Py<PyAny>>,
    ) -> PyResult<(CoreTree, String)> {
        let writer = self.writer.take().ok_or_else(finished)?;
        let attributes: serde_json::Value = serde_json::from_str(attributes)
            .map_err(|e| to_py(tspvol_core::Error::parameter("store attributes", e.to_string())))?;
        let report = progress_callback(progress);
        let (tree, source, meta): (_, Arc<dyn BrickSource>, _) =
            interruptible_to_the_end(py, &self.cancel, || match writer {
                Writer::Memory(w) => w.finish(&report).map(|(t, b)| (t, Arc::new(b) as _, serde_json::json!({}))),
                Writer::Store(w) => w.finish(attributes, &report).map(|(t, s, m)| (t, Arc::new(s) as _, m)),
            })?;
        Ok((CoreTree { tree: Arc::new(tree), source }, meta.to_string()))
    }

    /// Drops the build: its bricks (and a store's partial folder) are removed.
    fn abort(&mut self, py: Python<'_>) {
        let writer = self.writer.take();
        py.detach(|| drop(writer));
    }
}

/// The grid, step count and build options of a series of `shape` (T, nz, ny, nx).
fn series(
    shape: (usize, usize, usize, usize),
    brick: usize,
    metric: &str,
    spacing: [f64; 3],
    origin: [f64; 3],
) -> PyResult<(Grid, usize, BuildOptions)> {
    let metric = Metric::parse(metric).map_err(to_py)?;
    let grid = Grid::new([shape.3, shape.2, shape.1], spacing, origin).map_err(to_py)?;
    Ok((grid, shape.0, BuildOptions { brick, metric }))
}

/// An object store implemented in Python (`tspvol.distributed.storage.ObjectStore`, over
/// fsspec): its methods `get(key, max)` (bytes or None), `put(key, data)`, `delete(key)`,
/// `is_empty()` and its attribute `url`. Called from any thread; each call takes the GIL.
struct PyObjects {
    store: Py<PyAny>,
    url: String,
}

/// A Python exception as the core's message: its class and text.
fn message(_py: Python<'_>, e: PyErr) -> String {
    e.to_string()
}

impl ObjectStore for PyObjects {
    fn get(&self, key: &str, max: u64) -> Result<Option<Vec<u8>>, String> {
        Python::attach(|py| {
            let value = self.store.bind(py).call_method1("get", (key, max)).map_err(|e| message(py, e))?;
            if value.is_none() {
                return Ok(None);
            }
            let bytes =
                value.cast::<PyBytes>().map_err(|_| format!("{}: get({key}) did not return bytes", self.url))?;
            Ok(Some(bytes.as_bytes().to_vec()))
        })
    }

    fn put(&self, key: &str, value: &[u8]) -> Result<(), String> {
        Python::attach(|py| {
            self.store
                .bind(py)
                .call_method1("put", (key, PyBytes::new(py, value)))
                .map(drop)
                .map_err(|e| message(py, e))
        })
    }

    fn delete(&self, key: &str) -> Result<(), String> {
        Python::attach(|py| self.store.bind(py).call_method1("delete", (key,)).map(drop).map_err(|e| message(py, e)))
    }

    fn is_empty(&self) -> Result<bool, String> {
        Python::attach(|py| {
            self.store.bind(py).call_method0("is_empty").and_then(|v| v.extract::<bool>()).map_err(|e| message(py, e))
        })
    }

    fn url(&self) -> String {
        self.url.clone()
    }
}

/// Where a store is, from Python: a path (str or os.PathLike) of a folder, or an object store
/// object (see `PyObjects`).
enum LocationArg {
    Dir(std::path::PathBuf),
    Objects(Py<PyAny>, String),
}

impl<'a, 'py> FromPyObject<'a, 'py> for LocationArg {
    type Error = PyErr;

    fn extract(obj: pyo3::Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        if let Ok(path) = obj.extract::<std::path::PathBuf>() {
            return Ok(LocationArg::Dir(path));
        }
        let url: String = obj.getattr("url")?.extract()?;
        Ok(LocationArg::Objects(obj.to_owned().unbind(), url))
    }
}

impl LocationArg {
    fn location(self) -> Location {
        match self {
            LocationArg::Dir(path) => Location::Dir(path),
            LocationArg::Objects(store, url) => Location::Objects(Arc::new(PyObjects { store, url })),
        }
    }
}

/// The location as Python gives it back: the folder's path, or the object store object.
fn location_to_py(py: Python<'_>, location: &Location, given: &Option<Py<PyAny>>) -> PyResult<Py<PyAny>> {
    match (location, given) {
        (Location::Dir(path), _) => Ok(path.clone().into_pyobject(py)?.into_any().unbind()),
        (Location::Objects(_), Some(store)) => Ok(store.clone_ref(py)),
        (Location::Objects(store), None) => Ok(store.url().into_pyobject(py)?.into_any().unbind()),
    }
}

/// A store build driven from here whose bricks are written and whose leaf statistics are
/// computed elsewhere (`CoreStepWriter`, `leaf_statistics`, in the workers of a cluster): the
/// target is checked and the place the parts write readied at once; `finish` merges the parts
/// and puts the store in place; dropping it (or `abort`) removes what was written.
#[pyclass(module = "tspvol._core")]
struct CorePartsBuild {
    build: Option<PartsBuild>,
    /// The Python object store the build writes to, if any.
    objects: Option<Py<PyAny>>,
}

impl CorePartsBuild {
    fn build(&self) -> PyResult<&PartsBuild> {
        self.build.as_ref().ok_or_else(finished)
    }
}

#[pymethods]
impl CorePartsBuild {
    #[new]
    fn new(
        py: Python<'_>,
        location: LocationArg,
        shape: (usize, usize, usize, usize),
        brick: usize,
        metric: &str,
        spacing: [f64; 3],
        origin: [f64; 3],
    ) -> PyResult<Self> {
        let (grid, steps, options) = series(shape, brick, metric, spacing, origin)?;
        let objects = match &location {
            LocationArg::Objects(store, _) => Some(store.clone_ref(py)),
            LocationArg::Dir(_) => None,
        };
        let target = location.location();
        let build = py.detach(|| PartsBuild::create(&target, grid, steps, options)).map_err(to_py)?;
        Ok(CorePartsBuild { build: Some(build), objects })
    }

    /// Where the parts write: a folder's path, or the object store.
    fn partial(&self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        location_to_py(py, &self.build()?.partial(), &self.objects)
    }

    #[getter]
    fn leaves(&self) -> PyResult<usize> {
        Ok(self.build()?.leaves())
    }

    /// `value_ranges`: every writer's (low, high); `brick_hash`: uint64 `[leaf * T + t]`;
    /// `leaves`: each leaf's float64 statistics (`leaf_statistics`), in leaf order.
    fn finish(
        &mut self,
        py: Python<'_>,
        value_ranges: Vec<(f32, f32)>,
        brick_hash: numpy::PyReadonlyArray1<'_, u64>,
        leaves: Vec<numpy::PyReadonlyArray1<'_, f64>>,
        attributes: &str,
    ) -> PyResult<(CoreTree, String)> {
        let build = self.build.take().ok_or_else(finished)?;
        let attributes: serde_json::Value = serde_json::from_str(attributes)
            .map_err(|e| to_py(tspvol_core::Error::parameter("store attributes", e.to_string())))?;
        let hashes = brick_hash.as_array().to_vec();
        let steps = hashes.len() / build.leaves().max(1);
        let stats = leaves
            .iter()
            .map(|l| LeafStats::from_values(&l.as_array().to_vec(), steps))
            .collect::<tspvol_core::Result<Vec<_>>>()
            .map_err(to_py)?;
        let ranges: Vec<[f32; 2]> = value_ranges.into_iter().map(|(a, b)| [a, b]).collect();
        let (tree, source, meta) = py.detach(|| build.finish(&ranges, hashes, stats, attributes)).map_err(to_py)?;
        Ok((CoreTree { tree: Arc::new(tree), source: Arc::new(source) }, meta.to_string()))
    }

    /// Drops the build: what was written is removed.
    fn abort(&mut self, py: Python<'_>) {
        let build = self.build.take();
        py.detach(|| drop(build));
    }
}

/// Writes the brick chunks of some steps of a `CorePartsBuild` at its `partial()` location.
#[pyclass(module = "tspvol._core")]
struct CoreStepWriter {
    writer: StepWriter,
}

#[pymethods]
impl CoreStepWriter {
    #[new]
    fn new(
        py: Python<'_>,
        partial: LocationArg,
        shape: (usize, usize, usize, usize),
        brick: usize,
        metric: &str,
        spacing: [f64; 3],
        origin: [f64; 3],
    ) -> PyResult<Self> {
        let (grid, steps, options) = series(shape, brick, metric, spacing, origin)?;
        let partial = partial.location();
        let writer = py.detach(|| StepWriter::new(&partial, grid, steps, options)).map_err(to_py)?;
        Ok(CoreStepWriter { writer })
    }

    /// Writes step t from a C-contiguous float32 (nz, ny, nx) array; returns the content hash
    /// of each leaf's brick (uint64, leaf order).
    fn write_step<'py>(
        &mut self,
        py: Python<'py>,
        t: usize,
        values: PyReadonlyArrayDyn<'py, f32>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let data = values.as_slice().map_err(|e| {
            to_py(tspvol_core::Error::parameter("step", format!("{t} is not a C-contiguous float32 array: {e}")))
        })?;
        let writer = &mut self.writer;
        let hashes = py.detach(|| writer.write_step(t, data)).map_err(to_py)?;
        Ok(hashes.into_pyarray(py).into_any())
    }

    /// (low, high) of the steps written so far (low > high while none had a finite voxel).
    #[getter]
    fn value_range(&self) -> (f32, f32) {
        let [a, b] = self.writer.value_range();
        (a, b)
    }
}

/// The statistics of `leaves` of a `CorePartsBuild` from their chunks at `partial`: one
/// float64 array per leaf (exact; `CorePartsBuild.finish` takes them back). `hashes` is uint64
/// `[i * T + t]` for leaf `leaves[i]`.
#[pyfunction]
#[allow(clippy::too_many_arguments)]
fn leaf_statistics<'py>(
    py: Python<'py>,
    partial: LocationArg,
    shape: (usize, usize, usize, usize),
    brick: usize,
    metric: &str,
    spacing: [f64; 3],
    origin: [f64; 3],
    leaves: Vec<usize>,
    hashes: numpy::PyReadonlyArray1<'py, u64>,
    value_range: (f32, f32),
) -> PyResult<Vec<Bound<'py, PyAny>>> {
    let (grid, steps, options) = series(shape, brick, metric, spacing, origin)?;
    let partial = partial.location();
    let hashes = hashes.as_array().to_vec();
    let stats = py
        .detach(|| {
            store::parts::leaf_statistics(
                &partial,
                grid,
                steps,
                options,
                &leaves,
                &hashes,
                [value_range.0, value_range.1],
            )
        })
        .map_err(to_py)?;
    Ok(stats.into_iter().map(|s| s.to_values().into_pyarray(py).into_any()).collect())
}

/// A `tspvol.Camera` as the core sees it, read from the object's attributes.
#[derive(FromPyObject)]
struct CameraArg {
    #[pyo3(attribute)]
    position: [f64; 3],
    #[pyo3(attribute)]
    look_at: [f64; 3],
    #[pyo3(attribute)]
    up: [f64; 3],
    #[pyo3(attribute)]
    fov: Option<f64>,
    #[pyo3(attribute)]
    height: Option<f64>,
}

impl CameraArg {
    fn camera(&self) -> Camera {
        let projection = match self.fov {
            Some(fov) => Projection::Perspective { fov },
            None => Projection::Orthographic { height: self.height },
        };
        Camera { position: self.position, look_at: self.look_at, up: self.up, projection }
    }
}

/// A `tspvol.TransferFunction` as the core sees it. `opacity` is None only when the Python
/// side has not chosen the data-dependent default yet (checks skip it then).
#[derive(FromPyObject)]
struct TransferArg<'py> {
    #[pyo3(attribute)]
    table: PyReadonlyArray2<'py, f32>,
    #[pyo3(attribute)]
    range: Option<(f64, f64)>,
    #[pyo3(attribute)]
    scale: String,
    #[pyo3(attribute)]
    opacity: Option<Vec<(f64, f64)>>,
    #[pyo3(attribute)]
    unit: Option<f64>,
}

impl TransferArg<'_> {
    fn transfer(&self) -> tspvol_core::Result<TransferFunction> {
        let table = self.table.as_array();
        if table.ncols() != 3 {
            return Err(tspvol_core::Error::parameter("transfer function", "the colour table must be (n, 3)"));
        }
        let scale = match self.scale.as_str() {
            "linear" => Scale::Linear,
            "log" => Scale::Log,
            other => {
                return Err(tspvol_core::Error::parameter(
                    "transfer function",
                    format!("unknown scale '{other}'; choose 'linear' or 'log'"),
                ))
            }
        };
        Ok(TransferFunction {
            colors: table.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect(),
            range: self.range.map(|(a, b)| [a, b]),
            scale,
            // One point that passes the checks, when the default is not chosen yet (rendering
            // refuses that case in `SettingsArg::settings`).
            opacity: self.opacity.as_ref().map_or(vec![[0.0, 0.0]], |o| o.iter().map(|&(v, a)| [v, a]).collect()),
            unit: self.unit,
        })
    }
}

/// An image side as given: its pixels when a `usize` holds them (the core refuses 0 and
/// sides above its largest), else the value's repr, refused by `pixels` with it.
struct Side(std::result::Result<usize, String>);

fn side(obj: &Bound<'_, PyAny>) -> PyResult<Side> {
    let pixels = obj.extract::<i64>().ok().and_then(|v| usize::try_from(v).ok());
    Ok(Side(pixels.ok_or_else(|| obj.repr().map_or_else(|_| "?".to_string(), |r| r.to_string()))))
}

impl Side {
    fn pixels(&self, name: &str) -> tspvol_core::Result<usize> {
        self.0.clone().map_err(|given| {
            let max = tspvol_core::render::camera::MAX_IMAGE_SIDE;
            tspvol_core::Error::parameter("image size", format!("{name} must be 1 to {max} pixels, got {given}"))
        })
    }
}

/// A `tspvol.RenderSettings`, read by field name: every setting that changes pixels.
#[derive(FromPyObject)]
struct SettingsArg<'py> {
    #[pyo3(attribute, from_py_with = side)]
    width: Side,
    #[pyo3(attribute, from_py_with = side)]
    height: Side,
    #[pyo3(attribute)]
    camera: Option<CameraArg>,
    #[pyo3(attribute)]
    transfer_function: Option<TransferArg<'py>>,
    #[pyo3(attribute)]
    step: f64,
    #[pyo3(attribute)]
    shading: bool,
    #[pyo3(attribute)]
    termination: f64,
    #[pyo3(attribute)]
    mode: String,
}

impl SettingsArg<'_> {
    /// The core's settings; `camera` and `transfer_function` must have been chosen.
    fn settings(&self) -> tspvol_core::Result<RenderSettings> {
        let (Some(camera), Some(transfer @ TransferArg { opacity: Some(_), .. })) =
            (&self.camera, &self.transfer_function)
        else {
            return Err(tspvol_core::Error::parameter(
                "render settings",
                "camera and transfer function must be chosen before rendering",
            ));
        };
        Ok(RenderSettings {
            width: self.width.pixels("width")?,
            height: self.height.pixels("height")?,
            camera: camera.camera(),
            transfer: transfer.transfer()?,
            step: self.step,
            shading: self.shading.then(Shading::default),
            termination: self.termination,
            mode: Mode::parse(&self.mode)?,
        })
    }
}

/// Checks a settings value as far as it goes without a tree (the camera and transfer function
/// when given).
#[pyfunction]
fn check_settings(settings: SettingsArg<'_>) -> PyResult<()> {
    let check = || -> tspvol_core::Result<()> {
        use tspvol_core::render::settings::{check_step, check_termination};
        let (width, height) = (settings.width.pixels("width")?, settings.height.pixels("height")?);
        tspvol_core::render::camera::check_image_size(width, height)?;
        check_step(settings.step)?;
        check_termination(settings.termination)?;
        Mode::parse(&settings.mode)?;
        if let Some(camera) = &settings.camera {
            camera.camera().validate()?;
        }
        match &settings.transfer_function {
            Some(t) => t.transfer()?.validate(),
            None => Ok(()),
        }
    };
    check().map_err(to_py)
}

/// DESIGN.md's default brick for a grid of (nx, ny, nz) voxels.
#[pyfunction]
fn default_brick(dims: [usize; 3]) -> usize {
    tspvol_core::tsp::octree::default_brick(dims)
}

/// Checks a camera as far as it goes without a grid.
#[pyfunction]
fn check_camera(camera: CameraArg) -> PyResult<()> {
    camera.camera().validate().map_err(to_py)
}

/// Checks a transfer function whose opacity may still be the data-dependent default.
#[pyfunction]
fn check_transfer_function(transfer: TransferArg<'_>) -> PyResult<()> {
    transfer.transfer().and_then(|t| t.validate()).map_err(to_py)
}

/// Checks every chunk and table of the store at `path` (`tspvol verify`): its problems (one
/// line each, naming the file), remarks that are not problems, and a summary line.
#[pyfunction]
fn verify_store(py: Python<'_>, path: std::path::PathBuf) -> PyResult<(Vec<String>, Vec<String>, String)> {
    let report = py.detach(|| store::verify(&path)).map_err(to_py)?;
    Ok((report.problems, report.notes, report.summary))
}

/// Puts back or removes what killed builds left beside the store at `path`
/// (`tspvol verify --repair`): one line per thing done.
#[pyfunction]
fn repair_store(py: Python<'_>, path: std::path::PathBuf) -> PyResult<Vec<String>> {
    py.detach(|| store::repair(&path)).map_err(to_py)
}

#[pyclass(module = "tspvol._core")]
struct CoreRenderer {
    renderer: Renderer,
    /// The tokens of the renders running now (several threads may render at once): `cancel`
    /// sets them all.
    running: Mutex<Vec<Cancel>>,
}

/// A render's token, listed in `CoreRenderer::running` while it lives.
struct Running<'a> {
    list: &'a Mutex<Vec<Cancel>>,
    cancel: Cancel,
}

impl<'a> Running<'a> {
    fn new(list: &'a Mutex<Vec<Cancel>>) -> Running<'a> {
        let cancel = Cancel::new();
        list.lock().unwrap_or_else(|e| e.into_inner()).push(cancel.clone());
        Running { list, cancel }
    }
}

impl Drop for Running<'_> {
    fn drop(&mut self) {
        let mut list = self.list.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(i) = list.iter().position(|c| c.same(&self.cancel)) {
            list.swap_remove(i);
        }
    }
}

fn frame_to_py<'py>(py: Python<'py>, frame: Frame) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
    let image = frame.image.into_pyarray(py).reshape([frame.height, frame.width, 4])?;
    Ok((image.into_any(), stats_to_py(py, &frame.stats)?))
}

/// A frame's (or a run's) statistics as a dict.
fn stats_to_py<'py>(py: Python<'py>, s: &FrameStats) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (k, v) in [
        ("ms", s.ms),
        ("traverse_ms", s.traverse_ms),
        ("render_ms", s.render_ms),
        ("composite_ms", s.composite_ms),
        ("stall_ms", s.stall_ms),
        ("predicted_psnr", s.predicted_psnr),
        ("planned_ms", s.planned_ms),
    ] {
        d.set_item(k, v)?;
    }
    for (k, v) in [
        ("items_mean", s.items_mean),
        ("items_data", s.items_data),
        ("items_skipped", s.items_skipped),
        ("images_reused", s.images_reused),
        ("images_rendered", s.images_rendered),
        ("bricks_loaded", s.bricks_loaded),
        ("bytes_read", s.bytes_read),
        ("cache_hits", s.cache_hits),
        ("samples", s.samples),
        ("samples_skipped", s.samples_skipped),
        ("cache_bytes", s.cache_bytes),
    ] {
        d.set_item(k, v)?;
    }
    Ok(d)
}

impl Drop for CoreRenderer {
    /// Stops the read-ahead thread without the GIL: a read it waits on may call into Python
    /// (an object store), which needs the GIL that this thread would otherwise hold.
    fn drop(&mut self) {
        let renderer = &mut self.renderer;
        Python::attach(|py| py.detach(|| renderer.set_prefetch(false)));
    }
}

#[pymethods]
impl CoreRenderer {
    #[new]
    #[pyo3(signature = (tree, settings, memory_budget, threads=None, prefetch=false))]
    fn new(
        tree: &CoreTree,
        settings: SettingsArg<'_>,
        memory_budget: usize,
        threads: Option<usize>,
        prefetch: bool,
    ) -> PyResult<CoreRenderer> {
        let settings = settings.settings().map_err(to_py)?;
        let mut renderer =
            Renderer::new(tree.tree.clone(), tree.source.clone(), settings, memory_budget, threads).map_err(to_py)?;
        renderer.set_prefetch(prefetch);
        Ok(CoreRenderer { renderer, running: Mutex::new(Vec::new()) })
    }

    /// Replaces every pixel-changing setting at once; images made under other settings are dropped.
    fn set_settings(&mut self, settings: SettingsArg<'_>) -> PyResult<()> {
        self.renderer.set_settings(settings.settings().map_err(to_py)?).map_err(to_py)
    }

    /// The frame at step t: with the tolerances (against colour errors when `colour`), or for
    /// `target_psnr` or `target_ms` when one is given (the tolerances then 0).
    #[pyo3(signature = (t, spatial_tol, temporal_tol, colour=false, target_psnr=None, target_ms=None))]
    #[allow(clippy::too_many_arguments)]
    fn render<'py>(
        &self,
        py: Python<'py>,
        t: i64,
        spatial_tol: f64,
        temporal_tol: f64,
        colour: bool,
        target_psnr: Option<f64>,
        target_ms: Option<f64>,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
        let quality = match (target_psnr, target_ms) {
            (Some(db), _) => Quality::Psnr(db),
            (None, Some(ms)) => Quality::Ms(ms),
            (None, None) => Quality::Tolerances { spatial: spatial_tol, temporal: temporal_tol, colour },
        };
        let run = Running::new(&self.running);
        let frame = interruptible_in(py, self.renderer.pool(), &run.cancel, || {
            self.renderer.render_cancellable(t, quality, &run.cancel)
        })?;
        frame_to_py(py, frame)
    }

    /// Renders a run of items (arrays `node, a, b, kind` as `CoreTree.select` gives them, in
    /// visibility order) and composites them into one premultiplied partial image: `(x0, y0,
    /// pixels (height, width, 4) float32, stats)`.
    fn render_items<'py>(
        &self,
        py: Python<'py>,
        node: numpy::PyReadonlyArray1<'py, i64>,
        a: numpy::PyReadonlyArray1<'py, i64>,
        b: numpy::PyReadonlyArray1<'py, i64>,
        kind: numpy::PyReadonlyArray1<'py, i64>,
    ) -> PyResult<(usize, usize, Bound<'py, PyAny>, Bound<'py, PyDict>)> {
        let tree = self.renderer.tree();
        let (node, a, b, kind) = (node.as_array(), a.as_array(), b.as_array(), kind.as_array());
        let bad = |i: usize| {
            to_py(tspvol_core::Error::parameter(
                "items",
                format!("item {i} ({}, [{}, {}], kind {}) is not an item of this tree", node[i], a[i], b[i], kind[i]),
            ))
        };
        if [a.len(), b.len(), kind.len()].iter().any(|&n| n != node.len()) {
            return Err(to_py(tspvol_core::Error::Shape("items: node, a, b and kind differ in length".into())));
        }
        let items = (0..node.len())
            .map(|i| {
                let (n, a, b) = (u32::try_from(node[i]), u32::try_from(a[i]), u32::try_from(b[i]));
                let (Ok(n), Ok(a), Ok(b)) = (n, a, b) else { return Err(bad(i)) };
                let kind = match kind[i] {
                    0 => tspvol_core::tsp::Kind::Mean,
                    1 => tspvol_core::tsp::Kind::Data,
                    _ => return Err(bad(i)),
                };
                // The span [a, b]: down the time tree along a (a span holds its own first step).
                let time = &tree.time;
                let mut s = 0;
                while (time.span(s).a, time.span(s).b) != (a, b) {
                    match time.children(s) {
                        Some(_) if (a as usize) < tree.steps && b >= a => s = time.child_containing(s, a as usize),
                        _ => return Err(bad(i)),
                    }
                }
                Ok(tspvol_core::tsp::Item { node: n, span: s as u32, a, b, kind })
            })
            .collect::<PyResult<Vec<_>>>()?;
        let run = Running::new(&self.running);
        let (image, stats) = interruptible_in(py, self.renderer.pool(), &run.cancel, || {
            self.renderer.render_items_cancellable(&items, &run.cancel)
        })?;
        let (x0, y0, w, h) = (image.x0, image.y0, image.width, image.height);
        let pixels = image.pixels.into_flattened().into_pyarray(py).reshape([h, w, 4])?;
        Ok((x0, y0, pixels.into_any(), stats_to_py(py, &stats)?))
    }

    /// The frame's straight-alpha image (height, width, 4) from the runs' partial images in
    /// visibility order, each `(x0, y0, pixels)` as `render_items` gives it.
    fn composite<'py>(
        &self,
        py: Python<'py>,
        partials: Vec<(usize, usize, PyReadonlyArrayDyn<'py, f32>)>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let images = partials
            .iter()
            .map(|(x0, y0, pixels)| {
                let shape = pixels.shape();
                let data = pixels.as_slice().map_err(|e| {
                    to_py(tspvol_core::Error::parameter("partial images", format!("not C-contiguous float32: {e}")))
                })?;
                if shape.len() != 3 || shape[2] != 4 {
                    return Err(to_py(tspvol_core::Error::Shape(format!(
                        "partial images: an image of shape {shape:?} is not (height, width, 4)"
                    ))));
                }
                let pixels = data.chunks_exact(4).map(|p| [p[0], p[1], p[2], p[3]]).collect();
                Ok(PartialImage { x0: *x0, y0: *y0, width: shape[1], height: shape[0], pixels })
            })
            .collect::<PyResult<Vec<_>>>()?;
        let image = py.detach(|| self.renderer.composite_partials(&images)).map_err(to_py)?;
        let s = self.renderer.settings();
        Ok(image.into_pyarray(py).reshape([s.height, s.width, 4])?.into_any())
    }

    fn render_reference<'py>(&self, py: Python<'py>, t: i64) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
        let run = Running::new(&self.running);
        let frame = interruptible_in(py, self.renderer.pool(), &run.cancel, || {
            self.renderer.render_reference_cancellable(t, &run.cancel)
        })?;
        frame_to_py(py, frame)
    }

    #[getter]
    fn get_prefetch(&self) -> bool {
        self.renderer.prefetch()
    }

    #[setter]
    fn set_prefetch(&mut self, py: Python<'_>, on: bool) {
        // Stopping joins the read-ahead thread, which may be reading a brick.
        py.detach(|| self.renderer.set_prefetch(on))
    }

    #[getter]
    fn bricks_prefetched(&self) -> u64 {
        self.renderer.bricks_prefetched()
    }

    fn threads(&self) -> usize {
        self.renderer.threads()
    }

    /// (bytes used, budget, entries)
    fn cache_usage(&self) -> (usize, usize, usize) {
        self.renderer.cache_usage()
    }

    fn clear_cache(&self) {
        self.renderer.clear_cache()
    }

    /// Stops the renders of this renderer running now (from other threads): each raises
    /// KeyboardInterrupt within a tile of rays and keeps nothing half-made in the cache.
    fn cancel(&self) {
        for c in self.running.lock().unwrap_or_else(|e| e.into_inner()).iter() {
            c.set();
        }
    }
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<CoreTree>()?;
    m.add_class::<CoreRenderer>()?;
    m.add_class::<CoreTreeWriter>()?;
    m.add_class::<CorePartsBuild>()?;
    m.add_class::<CoreStepWriter>()?;
    m.add_function(wrap_pyfunction!(leaf_statistics, m)?)?;
    m.add_function(wrap_pyfunction!(check_settings, m)?)?;
    m.add_function(wrap_pyfunction!(check_camera, m)?)?;
    m.add_function(wrap_pyfunction!(default_brick, m)?)?;
    m.add_function(wrap_pyfunction!(check_transfer_function, m)?)?;
    m.add_function(wrap_pyfunction!(verify_store, m)?)?;
    m.add_function(wrap_pyfunction!(repair_store, m)?)?;
    m.add("DEFAULT_MEMORY_BUDGET", tspvol_core::render::renderer::DEFAULT_MEMORY_BUDGET)?;
    m.add("DEFAULT_TERMINATION", tspvol_core::render::renderer::DEFAULT_TERMINATION)?;
    m.add("MIN_STEP", tspvol_core::render::settings::MIN_STEP)?;
    m.add("FORMAT_VERSION", tspvol_core::store::FORMAT_VERSION)?;
    Ok(())
}
