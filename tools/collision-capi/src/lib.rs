//! The collision checker of the two-unit reference arm (large + medium, no tool) behind a C ABI:
//! `tools/ompl-bench` hands it to OMPL as its state validity checker, so both planners are
//! compared on the very same checker.
//!
//! ```c
//! void *pbt_checker_open(const char *scene);                 // a reference name or a file; NULL on error
//! int pbt_checker_free(void *h, const double *q, size_t n, const char *modes);  // 1 free, 0 not, -1 bad input
//! void pbt_checker_close(void *h);
//! ```
#![allow(unsafe_code)]

use pbt_collision::{CollisionModel, ModelOptions};
use pbt_model::{ArmSpec, ModeString};
use std::ffi::{c_char, c_int, CStr};

/// An opened checker: the model and the checker's buffers.
pub struct Handle {
    model: &'static CollisionModel,
    checker: pbt_collision::Checker<'static>,
}

/// Opens the checker for `scene`; null when the scene cannot be read (the reason on stderr).
///
/// # Safety
/// `scene` is a NUL-terminated string.
#[no_mangle]
pub unsafe extern "C" fn pbt_checker_open(scene: *const c_char) -> *mut Handle {
    if scene.is_null() {
        return std::ptr::null_mut();
    }
    // SAFETY: the caller passes a NUL-terminated string.
    let name = unsafe { CStr::from_ptr(scene) }
        .to_string_lossy()
        .into_owned();
    let scene = match pbt_scene::resolve(&name) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("pbt_checker_open: {e}");
            return std::ptr::null_mut();
        }
    };
    let arm = ArmSpec::demo_two_units();
    let model = match CollisionModel::new(&arm, &scene, ModelOptions::for_scene(&scene)) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("pbt_checker_open: {e}");
            return std::ptr::null_mut();
        }
    };
    // The model lives until pbt_checker_close, which frees both.
    let model: &'static CollisionModel = Box::leak(Box::new(model));
    Box::into_raw(Box::new(Handle {
        model,
        checker: model.checker(),
    }))
}

/// 1 when `q` (n joint values) in `modes` touches neither the scene nor the arm itself, 0 when
/// it does, -1 for bad input.
///
/// # Safety
/// `h` comes from [`pbt_checker_open`]; `q` points to `n` doubles; `modes` is NUL-terminated.
#[no_mangle]
pub unsafe extern "C" fn pbt_checker_free(
    h: *mut Handle,
    q: *const f64,
    n: usize,
    modes: *const c_char,
) -> c_int {
    if h.is_null() || q.is_null() || modes.is_null() {
        return -1;
    }
    // SAFETY: the caller keeps the contract above.
    let (h, q, modes) = unsafe {
        (
            &mut *h,
            std::slice::from_raw_parts(q, n),
            CStr::from_ptr(modes),
        )
    };
    let Ok(modes) = modes.to_string_lossy().parse::<ModeString>() else {
        return -1;
    };
    match (
        h.checker.collides(q, &modes),
        h.checker.self_collides(q, &modes),
    ) {
        (Ok(None), Ok(None)) => 1,
        (Ok(_), Ok(_)) => 0,
        _ => -1,
    }
}

/// Frees a checker.
///
/// # Safety
/// `h` comes from [`pbt_checker_open`] and is not used afterwards.
#[no_mangle]
pub unsafe extern "C" fn pbt_checker_close(h: *mut Handle) {
    if h.is_null() {
        return;
    }
    // SAFETY: `h` and its model were leaked by pbt_checker_open and are freed once, here.
    unsafe {
        let handle = Box::from_raw(h);
        let model: *const CollisionModel = handle.model;
        drop(handle);
        drop(Box::from_raw(model as *mut CollisionModel));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_through_the_c_abi() {
        // SAFETY: NUL-terminated literals, arrays of the given length, the handle closed once.
        unsafe {
            let h = pbt_checker_open(c"table".as_ptr());
            assert!(!h.is_null());
            let folded = [0.0, std::f64::consts::PI, 0.0, std::f64::consts::PI];
            assert_eq!(pbt_checker_free(h, folded.as_ptr(), 4, c"PP".as_ptr()), 1);
            // Stretched straight up: unit 2's lower link under the shelf.
            let up = [0.0; 4];
            assert_eq!(pbt_checker_free(h, up.as_ptr(), 4, c"BB".as_ptr()), 0);
            assert_eq!(pbt_checker_free(h, up.as_ptr(), 4, c"XX".as_ptr()), -1);
            assert_eq!(pbt_checker_free(h, up.as_ptr(), 3, c"BB".as_ptr()), -1);
            pbt_checker_close(h);
            assert!(pbt_checker_open(c"attic".as_ptr()).is_null());
        }
    }
}
