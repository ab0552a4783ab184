//! numpy float64 arrays in and out, with pyo3 alone.
//!
//! The `numpy` crate is not used: it turns on features of num-complex and num-integer that
//! the CLI's build lacks, which would make `cargo test --workspace` and `cargo run` build
//! two copies of nalgebra and everything above it (docs/batch.md, "One build"). The
//! limited API of CPython 3.9 has no buffer protocol, so an array's memory is read through
//! numpy's `PyArrayObject` header, the part of numpy's C ABI that every numpy since 1.0
//! shares (numpy/ndarraytypes.h: `PyObject_HEAD; char *data; int nd; npy_intp *dimensions;
//! npy_intp *strides; PyObject *base; PyArray_Descr *descr; int flags;`), and only after
//! `isinstance(obj, numpy.ndarray)` holds. Any layout is read (C, Fortran, strided,
//! negative strides, unaligned) and copied out in C order while the GIL is held; a
//! float64 of the other byte order is converted by numpy first; any other dtype is a
//! `TypeError`. Outputs are fresh `numpy.empty` arrays (C order, aligned, writable)
//! filled the same way.

use pyo3::exceptions::{PyRuntimeError, PyTypeError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyTuple;
use std::os::raw::{c_char, c_int};

/// numpy's `PyArrayObject` header (numpy/ndarraytypes.h, `PyArrayObject_fields`), up to
/// `flags`; the fields after it are not read.
#[repr(C)]
struct ArrayHeader {
    ob_refcnt: isize,
    ob_type: *mut std::ffi::c_void,
    data: *mut c_char,
    nd: c_int,
    dimensions: *const isize,
    strides: *const isize,
    base: *mut std::ffi::c_void,
    descr: *mut std::ffi::c_void,
    flags: c_int,
}

/// What is looked up in numpy once per interpreter.
struct Numpy {
    ndarray: Py<PyAny>,
    empty: Py<PyAny>,
    ascontiguousarray: Py<PyAny>,
    float64: Py<PyAny>,
}

static NUMPY: PyOnceLock<Numpy> = PyOnceLock::new();

fn numpy(py: Python<'_>) -> PyResult<&Numpy> {
    NUMPY.get_or_try_init(py, || {
        let np = py.import("numpy")?;
        let float64 = np.getattr("dtype")?.call1(("float64",))?;
        Ok(Numpy {
            ndarray: np.getattr("ndarray")?.unbind(),
            empty: np.getattr("empty")?.unbind(),
            ascontiguousarray: np.getattr("ascontiguousarray")?.unbind(),
            float64: float64.unbind(),
        })
    })
}

/// A float64 array copied out in C order, with its shape.
pub struct Array {
    /// The shape.
    pub shape: Vec<usize>,
    /// The values in C (row-major) order.
    pub values: Vec<f64>,
}

/// The type of `obj` (and its dtype, when it has one), for a `TypeError`.
pub fn describe(obj: &Bound<'_, PyAny>) -> String {
    let ty = obj
        .get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "?".into());
    match obj.getattr("dtype") {
        Ok(d) => format!("{ty} of dtype {d}"),
        Err(_) => ty,
    }
}

/// Copies `obj`, which must be a `numpy.ndarray` of float64, out in C order.
pub fn read(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Array> {
    let py = obj.py();
    let np = numpy(py)?;
    if !obj.is_instance(np.ndarray.bind(py))? {
        return Err(PyTypeError::new_err(format!(
            "{what}: expected a numpy float64 array, got {} \
             (convert with numpy.asarray(x, dtype=numpy.float64))",
            describe(obj)
        )));
    }
    // SAFETY: `obj` is an instance of numpy.ndarray (or a subclass), whose objects start
    // with the header above; we hold the GIL and a reference to `obj` while reading it.
    let descr = unsafe { (*(obj.as_ptr() as *const ArrayHeader)).descr };
    if descr == np.float64.as_ptr() as *mut _ {
        return Ok(unsafe { copy(obj) });
    }
    let dtype = obj.getattr("dtype")?;
    let kind: String = dtype.getattr("kind")?.extract()?;
    let itemsize: usize = dtype.getattr("itemsize")?.extract()?;
    if kind != "f" || itemsize != 8 {
        return Err(PyTypeError::new_err(format!(
            "{what}: expected a numpy float64 array, got {} \
             (convert with numpy.asarray(x, dtype=numpy.float64))",
            describe(obj)
        )));
    }
    // A float64 of the other byte order (or an equal descriptor that is not numpy's own):
    // numpy converts it to native float64.
    let native = np
        .ascontiguousarray
        .bind(py)
        .call1((obj, np.float64.bind(py)))?;
    let d = unsafe { (*(native.as_ptr() as *const ArrayHeader)).descr };
    let same: bool = native
        .getattr("dtype")?
        .eq(np.float64.bind(py))
        .unwrap_or(false);
    if !native.is_instance(np.ndarray.bind(py))? || (d != np.float64.as_ptr() as *mut _ && !same) {
        return Err(PyTypeError::new_err(format!(
            "{what}: could not convert {} to native float64",
            describe(obj)
        )));
    }
    // SAFETY: as above, `native` is a numpy.ndarray of native float64.
    Ok(unsafe { copy(&native) })
}

/// Copies a native float64 ndarray out in C order.
///
/// # Safety
/// `obj` must be a `numpy.ndarray` whose dtype is native float64, and the GIL held.
unsafe fn copy(obj: &Bound<'_, PyAny>) -> Array {
    let h = unsafe { &*(obj.as_ptr() as *const ArrayHeader) };
    let nd = h.nd.max(0) as usize;
    let dims: Vec<isize> = (0..nd).map(|k| unsafe { *h.dimensions.add(k) }).collect();
    let strides: Vec<isize> = (0..nd).map(|k| unsafe { *h.strides.add(k) }).collect();
    let shape: Vec<usize> = dims.iter().map(|&d| d.max(0) as usize).collect();
    let n: usize = shape.iter().product();
    let mut values = Vec::with_capacity(n);
    if n > 0 {
        let mut index = vec![0usize; nd];
        for _ in 0..n {
            let offset: isize = index
                .iter()
                .zip(&strides)
                .map(|(&i, &s)| i as isize * s)
                .sum();
            // SAFETY: numpy guarantees data + Σ index·stride is an element for every
            // in-range index; elements may be unaligned.
            values.push(unsafe { std::ptr::read_unaligned(h.data.offset(offset) as *const f64) });
            for k in (0..nd).rev() {
                index[k] += 1;
                if index[k] < shape[k] {
                    break;
                }
                index[k] = 0;
            }
        }
    }
    Array { shape, values }
}

/// A new C-ordered float64 array of `shape` holding `values` (C order).
pub fn new<'py>(py: Python<'py>, shape: &[usize], values: &[f64]) -> PyResult<Bound<'py, PyAny>> {
    let n: usize = shape.iter().product();
    if n != values.len() {
        return Err(PyRuntimeError::new_err(format!(
            "internal: {} values for shape {shape:?}",
            values.len()
        )));
    }
    let np = numpy(py)?;
    let a = np
        .empty
        .bind(py)
        .call1((PyTuple::new(py, shape)?, np.float64.bind(py)))?;
    // SAFETY: numpy.empty(shape, float64) returns a fresh, C-contiguous, aligned, writable
    // ndarray of n float64 values; checked to be an ndarray of float64 before writing.
    let h = unsafe { &*(a.as_ptr() as *const ArrayHeader) };
    if !a.is_instance(np.ndarray.bind(py))? || h.descr != np.float64.as_ptr() as *mut _ {
        return Err(PyRuntimeError::new_err(
            "internal: numpy.empty returned no float64 array",
        ));
    }
    let data = h.data as *mut f64;
    for (k, v) in values.iter().enumerate() {
        unsafe { data.add(k).write(*v) };
    }
    Ok(a)
}
