//! The one place where core errors become Python exceptions: each `Error` variant maps onto a
//! class of `tspvol.errors`.

use pyo3::prelude::*;
use pyo3::types::PyModule;
use tspvol_core::Error;

pub fn to_py(err: Error) -> PyErr {
    let class = match &err {
        Error::Shape(_) => "ShapeError",
        Error::NonFinite { .. } => "NonFiniteError",
        Error::Parameter { .. } => "ParameterError",
        Error::StepOutOfRange { .. } => "StepOutOfRangeError",
        Error::Camera(_) => "CameraError",
        Error::Store(_) => "StoreError",
        Error::NotFound(_) => "StoreNotFoundError",
        // Work stopped by Ctrl-C (or by a cancel from Python) is Python's own interruption.
        Error::Interrupted => return pyo3::exceptions::PyKeyboardInterrupt::new_err(err.to_string()),
    };
    let message = err.to_string();
    Python::attach(|py| {
        let made = PyModule::import(py, "tspvol.errors")
            .and_then(|m| m.getattr(class))
            .and_then(|cls| cls.call1((message.clone(),)));
        match made {
            Ok(instance) => PyErr::from_value(instance),
            Err(e) => e,
        }
    })
}
