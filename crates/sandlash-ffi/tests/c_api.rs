//! The C API called as C calls it (through the `extern "C"` functions, with raw
//! pointers): bad input gives a status and a message and leaves the state alone; the
//! filters equal the core's own `Estimator` bit for bit; and, under a counting global
//! allocator, model init, filter init, steps and reads allocate nothing (errors
//! included).

use std::alloc::{GlobalAlloc, Layout, System};
use std::ffi::CStr;
use std::ptr::{null, null_mut};
use std::sync::atomic::{AtomicUsize, Ordering};

use sandlash_core::{Backlash, Estimator, FilterState, Method, Model, ModelSpec};
use sandlash_ffi::*;

/// Counts the allocations made by the thread that set `COUNTING_THREAD`.
struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
thread_local! {
    static COUNTING: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// A buffer aligned to 8 bytes of at least `bytes` bytes.
fn buffer(bytes: usize) -> Vec<u64> {
    vec![0u64; bytes.div_ceil(8)]
}

struct Paper {
    a11: [f64; 4],
    b11: [f64; 2],
    c1: [f64; 2],
    a22: [f64; 4],
    b22: [f64; 2],
    c2: [f64; 2],
    q: [f64; 16],
    r: [f64; 1],
}

fn paper() -> Paper {
    let mut q = [0.0; 16];
    for i in 0..4 {
        q[i * 4 + i] = 0.005;
    }
    Paper { a11: [0.25, 0.0, 0.1, 0.75], b11: [0.05, 0.0], c1: [0.4, 0.5], a22: [0.5, 0.0, 0.3, 0.4], b22: [0.9, 0.0], c2: [0.3, 0.2], q,
            r: [2e-4] }
}

fn arrays(p: &Paper) -> SandlashModelArrays {
    SandlashModelArrays { n1: 2, n2: 2, p: 1, p1: 0, a11: p.a11.as_ptr(), b11: p.b11.as_ptr(), c1: p.c1.as_ptr(), a22: p.a22.as_ptr(),
                          b22: p.b22.as_ptr(), cy1: null(), c2: p.c2.as_ptr(), offset: null(), q: p.q.as_ptr(), r: p.r.as_ptr(),
                          m1: 0.8, m2: 1.0, d1: 0.01, d2: 0.03, v0: 0.0 }
}

fn core_model(p: &Paper) -> Model {
    Model::new(&ModelSpec { n1: 2, n2: 2, p: 1, p1: 0, a11: &p.a11, b11: &p.b11, c1: &p.c1,
                            backlash: Backlash { m1: 0.8, m2: 1.0, d1: 0.01, d2: 0.03, v0: 0.0 }, a22: &p.a22, b22: &p.b22, cy1: &[],
                            c2: &p.c2, offset: &[0.0], q: &p.q, r: &p.r })
    .unwrap()
}

fn message() -> String {
    unsafe { CStr::from_ptr(sandlash_last_error_message()) }.to_str().unwrap().to_owned()
}

fn identity(n: usize) -> Vec<f64> {
    let mut p = vec![0.0; n * n];
    for i in 0..n {
        p[i * n + i] = 1.0;
    }
    p
}

#[test]
fn every_filter_equals_the_core_estimator_bit_for_bit() {
    let p = paper();
    let a = arrays(&p);
    let mut model = buffer(sandlash_model_size());
    let mm = model.as_mut_ptr() as *mut core::ffi::c_void;
    assert_eq!(unsafe { sandlash_model_init(mm, model.len() * 8, &a) }, SandlashStatus::Ok);
    let m = core_model(&p);
    let (x0, p0) = ([0.5; 4], identity(4));
    for (code, method) in [(0, Method::Mkf), (1, Method::Skf), (2, Method::Kf), (3, Method::Ukf)] {
        let mut filter = buffer(sandlash_filter_size());
        let ff = filter.as_mut_ptr() as *mut core::ffi::c_void;
        assert_eq!(unsafe { sandlash_filter_init(ff, filter.len() * 8, mm, code, x0.as_ptr(), 4, p0.as_ptr(), 16) }, SandlashStatus::Ok);
        let mut reference = Estimator::new(&m, method, &x0, &p0).unwrap();
        for k in 0..80 {
            let u = 5.0 * (0.05 * k as f64).sin();
            let y = [if k % 7 == 3 { f64::NAN } else { 0.3 * (0.05 * k as f64 - 0.5).sin() }];
            let mut updated = -1;
            assert_eq!(unsafe { sandlash_filter_step(ff, mm, u, y.as_ptr(), 1, &mut updated) }, SandlashStatus::Ok);
            let up = reference.step(&m, u, &y).unwrap();
            assert_eq!(updated, up as i32);
            let (mut x, mut cov, mut e, mut s) = ([0.0; 4], [0.0; 16], [0.0; 1], [0.0; 1]);
            let (mut zone, mut v, mut upd) = (0, 0.0, 0);
            unsafe {
                assert_eq!(sandlash_filter_x(ff, x.as_mut_ptr(), 4), SandlashStatus::Ok);
                assert_eq!(sandlash_filter_cov(ff, cov.as_mut_ptr(), 16), SandlashStatus::Ok);
                assert_eq!(sandlash_filter_innovation(ff, e.as_mut_ptr(), 1, s.as_mut_ptr(), 1), SandlashStatus::Ok);
                assert_eq!(sandlash_filter_backlash(ff, &mut zone, &mut v, &mut upd), SandlashStatus::Ok);
            }
            let mut cov_ref = [0.0; 16];
            reference.cov_into(&mut cov_ref);
            let bits = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(bits(&x, reference.x()) && bits(&cov, &cov_ref), "{method:?} at {k}");
            assert!(bits(&e, reference.innovation()) && bits(&s, reference.innovation_cov()));
            assert_eq!((zone, v.to_bits(), upd), (reference.zone() as i32, reference.v().to_bits(), reference.updated() as i32));
        }
        let (mut n, mut pp, mut k) = (0, 0, 0);
        assert_eq!(unsafe { sandlash_filter_dims(ff, &mut n, &mut pp, &mut k) }, SandlashStatus::Ok);
        assert_eq!((n, pp, k), (4, 1, 80));
    }
}

#[test]
fn bad_input_gives_a_status_and_a_message() {
    let p = paper();
    let mut model = buffer(sandlash_model_size());
    let mm = model.as_mut_ptr() as *mut core::ffi::c_void;
    let len = model.len() * 8;
    unsafe {
        // NULL pointers
        assert_eq!(sandlash_model_init(null_mut(), len, &arrays(&p)), SandlashStatus::NullPointer);
        assert_eq!(sandlash_model_init(mm, len, null()), SandlashStatus::NullPointer);
        assert!(message().contains("arrays is NULL"), "{}", message());
        let mut a = arrays(&p);
        a.q = null();
        assert_eq!(sandlash_model_init(mm, len, &a), SandlashStatus::NullPointer);
        assert!(message().contains("arrays.q"), "{}", message());
        // a buffer too small, and misaligned
        assert_eq!(sandlash_model_init(mm, sandlash_model_size() - 1, &arrays(&p)), SandlashStatus::BufferTooSmall);
        assert!(message().contains("model buffer has"), "{}", message());
        let mut big = buffer(sandlash_model_size() + 16);
        let odd = (big.as_mut_ptr() as *mut u8).add(4) as *mut core::ffi::c_void;
        assert_eq!(sandlash_model_init(odd, sandlash_model_size() + 8, &arrays(&p)), SandlashStatus::Misaligned);
        // non-finite and invalid parameters, too many states
        let mut a = arrays(&p);
        a.m1 = f64::NAN;
        assert_eq!(sandlash_model_init(mm, len, &a), SandlashStatus::NonFinite);
        assert!(message().contains("m1"), "{}", message());
        let mut a = arrays(&p);
        a.d2 = -0.1;
        assert_eq!(sandlash_model_init(mm, len, &a), SandlashStatus::Invalid);
        assert_eq!(message(), "model: d2 must be >= 0");
        let bad_q = { let mut q = p.q; q[5] = f64::INFINITY; q };
        let mut a = arrays(&p);
        a.q = bad_q.as_ptr();
        assert_eq!(sandlash_model_init(mm, len, &a), SandlashStatus::NonFinite);
        assert_eq!(message(), "model: Q has a non-finite entry at flat index 5");
        let mut a = arrays(&p);
        a.n2 = 15;
        assert_eq!(sandlash_model_init(mm, len, &a), SandlashStatus::TooLarge);
        let mut a = arrays(&p);
        a.n1 = usize::MAX;
        assert_eq!(sandlash_model_init(mm, len, &a), SandlashStatus::TooLarge);
        let mut a = arrays(&p);
        a.p1 = 2;
        assert_eq!(sandlash_model_init(mm, len, &a), SandlashStatus::Invalid);

        // a model never initialised
        let mut filter = buffer(sandlash_filter_size());
        let ff = filter.as_mut_ptr() as *mut core::ffi::c_void;
        let flen = filter.len() * 8;
        let (x0, p0) = ([0.0; 4], identity(4));
        assert_eq!(sandlash_filter_init(ff, flen, mm, 0, x0.as_ptr(), 4, p0.as_ptr(), 16), SandlashStatus::NotInitialized);
        assert!(message().contains("sandlash_model_init"), "{}", message());
        assert_eq!(sandlash_model_init(mm, len, &arrays(&p)), SandlashStatus::Ok);
        let (mut n1, mut n2, mut pp, mut p1) = (0, 0, 0, 9);
        assert_eq!(sandlash_model_dims(mm, &mut n1, &mut n2, &mut pp, &mut p1), SandlashStatus::Ok);
        assert_eq!((n1, n2, pp, p1), (2, 2, 1, 0));

        // the filter: unknown method, wrong prior length, non-finite prior, small buffer
        assert_eq!(sandlash_filter_init(ff, flen, mm, 4, x0.as_ptr(), 4, p0.as_ptr(), 16), SandlashStatus::UnknownMethod);
        assert_eq!(message(), "method 4 is not one of 0 (mkf), 1 (skf), 2 (kf), 3 (ukf)");
        assert_eq!(sandlash_filter_init(ff, flen, mm, 0, x0.as_ptr(), 3, p0.as_ptr(), 16), SandlashStatus::Dimension);
        assert_eq!(message(), "prior: x0 has 3 entries, expected 4");
        let nan_x0 = [0.0, f64::NAN, 0.0, 0.0];
        assert_eq!(sandlash_filter_init(ff, flen, mm, 0, nan_x0.as_ptr(), 4, p0.as_ptr(), 16), SandlashStatus::NonFinite);
        assert_eq!(sandlash_filter_init(ff, flen, mm, 0, null(), 4, p0.as_ptr(), 16), SandlashStatus::NullPointer);
        assert_eq!(sandlash_filter_init(ff, 100, mm, 0, x0.as_ptr(), 4, p0.as_ptr(), 16), SandlashStatus::BufferTooSmall);
        // a filter never initialised
        let y = [0.1];
        assert_eq!(sandlash_filter_step(ff, mm, 0.0, y.as_ptr(), 1, null_mut()), SandlashStatus::NotInitialized);
        let mut x = [0.0; 4];
        assert_eq!(sandlash_filter_x(ff, x.as_mut_ptr(), 4), SandlashStatus::NotInitialized);
        assert_eq!(sandlash_filter_x(null(), x.as_mut_ptr(), 4), SandlashStatus::NullPointer);

        assert_eq!(sandlash_filter_init(ff, flen, mm, 0, x0.as_ptr(), 4, p0.as_ptr(), 16), SandlashStatus::Ok);
        assert_eq!(sandlash_filter_step(ff, mm, 0.3, y.as_ptr(), 1, null_mut()), SandlashStatus::Ok);
        let mut before = [0.0; 4];
        assert_eq!(sandlash_filter_x(ff, before.as_mut_ptr(), 4), SandlashStatus::Ok);
        // a failed step leaves the filter as it was
        assert_eq!(sandlash_filter_step(ff, mm, f64::NAN, y.as_ptr(), 1, null_mut()), SandlashStatus::NonFinite);
        assert!(message().starts_with("step: u has a non-finite entry"), "{}", message());
        let inf = [f64::INFINITY];
        assert_eq!(sandlash_filter_step(ff, mm, 0.0, inf.as_ptr(), 1, null_mut()), SandlashStatus::NonFinite);
        let two = [0.1, 0.2];
        assert_eq!(sandlash_filter_step(ff, mm, 0.0, two.as_ptr(), 2, null_mut()), SandlashStatus::Dimension);
        assert_eq!(message(), "step: y has 2 entries, expected 1");
        assert_eq!(sandlash_filter_step(ff, mm, 0.0, null(), 1, null_mut()), SandlashStatus::NullPointer);
        let (mut k, mut after) = (0, [0.0; 4]);
        assert_eq!(sandlash_filter_dims(ff, null_mut(), null_mut(), &mut k), SandlashStatus::Ok);
        assert_eq!(sandlash_filter_x(ff, after.as_mut_ptr(), 4), SandlashStatus::Ok);
        assert_eq!((k, before.map(f64::to_bits)), (1, after.map(f64::to_bits)));
        // output buffers too small
        assert_eq!(sandlash_filter_x(ff, after.as_mut_ptr(), 3), SandlashStatus::BufferTooSmall);
        assert_eq!(message(), "out (x) has 24 bytes, expected at least 32");
        let mut cov = [0.0; 16];
        assert_eq!(sandlash_filter_cov(ff, cov.as_mut_ptr(), 15), SandlashStatus::BufferTooSmall);
        // a filter is not a tracker
        let mut theta = [0.0; 3];
        assert_eq!(sandlash_tracker_theta(ff, theta.as_mut_ptr(), null_mut()), SandlashStatus::Invalid);
        // the names of the statuses
        assert_eq!(CStr::from_ptr(sandlash_status_name(2)).to_str().unwrap(), "buffer too small");
        assert_eq!(CStr::from_ptr(sandlash_status_name(99)).to_str().unwrap(), "unknown status");
    }
}

#[test]
fn the_error_message_is_per_thread() {
    let p = paper();
    let mut model = buffer(sandlash_model_size());
    let mm = model.as_mut_ptr() as *mut core::ffi::c_void;
    let mut a = arrays(&p);
    a.m2 = 0.0;
    assert_eq!(unsafe { sandlash_model_init(mm, model.len() * 8, &a) }, SandlashStatus::Invalid);
    let other = std::thread::spawn(|| {
        let before = message();
        assert_eq!(unsafe { sandlash_model_init(null_mut(), 0, null()) }, SandlashStatus::NullPointer);
        (before, message())
    })
    .join()
    .unwrap();
    assert_eq!(other.0, "");
    assert_eq!(other.1, "model buffer");
    assert_eq!(message(), "model: m2 must be > 0");
}

#[test]
fn the_tracker_follows_its_parameters() {
    let p = paper();
    let mut model = buffer(sandlash_model_size());
    let mm = model.as_mut_ptr() as *mut core::ffi::c_void;
    assert_eq!(unsafe { sandlash_model_init(mm, model.len() * 8, &arrays(&p)) }, SandlashStatus::Ok);
    let mut filter = buffer(sandlash_filter_size());
    let ff = filter.as_mut_ptr() as *mut core::ffi::c_void;
    let mut cfg = SandlashTrackConfig { theta0: [0.01, 0.03, 1.0], theta_cov0: [0.0; 9], q_theta: [1e-8, 1e-8, 0.0], track_m2: 0 };
    cfg.theta_cov0[0] = 1e-4;
    cfg.theta_cov0[4] = 1e-4;
    let (x0, p0) = ([0.0; 4], identity(4));
    unsafe {
        assert_eq!(sandlash_tracker_init(ff, filter.len() * 8, mm, x0.as_ptr(), 4, p0.as_ptr(), 16, &cfg), SandlashStatus::Ok);
        for k in 0..50 {
            let y = [0.2 * (0.05 * k as f64).sin()];
            assert_eq!(sandlash_filter_step(ff, mm, 5.0 * (0.05 * k as f64).sin(), y.as_ptr(), 1, null_mut()), SandlashStatus::Ok);
        }
        let (mut theta, mut cov) = ([0.0; 3], [0.0; 9]);
        assert_eq!(sandlash_tracker_theta(ff, theta.as_mut_ptr(), cov.as_mut_ptr()), SandlashStatus::Ok);
        // m2 is held at its prior; d1, d2 moved from theirs with a variance kept >= 0
        assert_eq!(theta[2], 1.0);
        assert!(theta.iter().all(|t| t.is_finite()) && cov[0] > 0.0 && cov[4] > 0.0 && cov[8] == 0.0);
        // a bad configuration: m2 fixed but given a variance
        cfg.q_theta[2] = 1e-6;
        assert_eq!(sandlash_tracker_init(ff, filter.len() * 8, mm, x0.as_ptr(), 4, p0.as_ptr(), 16, &cfg), SandlashStatus::Invalid);
        assert!(message().starts_with("tracker: "), "{}", message());
    }
}

#[test]
fn init_step_and_reads_allocate_nothing() {
    let p = paper();
    let a = arrays(&p);
    let mut model = buffer(sandlash_model_size());
    let mut filter = buffer(sandlash_filter_size());
    let (mm, ff) = (model.as_mut_ptr() as *mut core::ffi::c_void, filter.as_mut_ptr() as *mut core::ffi::c_void);
    let (mlen, flen) = (model.len() * 8, filter.len() * 8);
    let (x0, p0) = ([0.5; 4], identity(4));
    let (mut x, mut cov) = ([0.0; 4], [0.0; 16]);
    // touch the thread-local message once before counting (its first use on a thread
    // may register it with the runtime)
    let _ = message();
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNTING.with(|c| c.set(true));
    unsafe {
        assert_eq!(sandlash_model_init(mm, mlen, &a), SandlashStatus::Ok);
        for method in 0..4 {
            assert_eq!(sandlash_filter_init(ff, flen, mm, method, x0.as_ptr(), 4, p0.as_ptr(), 16), SandlashStatus::Ok);
            for k in 0..30 {
                let y = [if k % 5 == 0 { f64::NAN } else { 0.01 * k as f64 }];
                assert_eq!(sandlash_filter_step(ff, mm, (0.1 * k as f64).sin(), y.as_ptr(), 1, null_mut()), SandlashStatus::Ok);
                assert_eq!(sandlash_filter_x(ff, x.as_mut_ptr(), 4), SandlashStatus::Ok);
                assert_eq!(sandlash_filter_cov(ff, cov.as_mut_ptr(), 16), SandlashStatus::Ok);
            }
            // errors too: the message is formatted into a fixed buffer
            assert_eq!(sandlash_filter_step(ff, mm, f64::NAN, x0.as_ptr(), 1, null_mut()), SandlashStatus::NonFinite);
        }
    }
    COUNTING.with(|c| c.set(false));
    assert_eq!(ALLOCATIONS.load(Ordering::SeqCst), 0, "the C API allocated");
    // the counter counts: a Vec made while counting is seen
    COUNTING.with(|c| c.set(true));
    let v = std::hint::black_box(vec![1u8; 10]);
    COUNTING.with(|c| c.set(false));
    assert_eq!((v.len(), ALLOCATIONS.load(Ordering::SeqCst)), (10, 1));
}

#[test]
fn filters_on_threads_sharing_one_model_equal_the_same_filters_run_alone() {
    // the thread rule: distinct filters over one model may step at the same time
    let p = paper();
    let mut model = buffer(sandlash_model_size());
    let mm = model.as_mut_ptr() as *mut core::ffi::c_void;
    assert_eq!(unsafe { sandlash_model_init(mm, model.len() * 8, &arrays(&p)) }, SandlashStatus::Ok);
    let model_addr = mm as usize;
    let run = move |method: i32| -> Vec<u64> {
        let mm = model_addr as *const core::ffi::c_void;
        let mut filter = buffer(sandlash_filter_size());
        let ff = filter.as_mut_ptr() as *mut core::ffi::c_void;
        let (x0, p0) = ([0.2; 4], identity(4));
        let mut out = Vec::new();
        unsafe {
            assert_eq!(sandlash_filter_init(ff, filter.len() * 8, mm, method, x0.as_ptr(), 4, p0.as_ptr(), 16), SandlashStatus::Ok);
            for k in 0..2000 {
                let y = [0.3 * (0.01 * k as f64).sin()];
                assert_eq!(sandlash_filter_step(ff, mm, 4.0 * (0.01 * k as f64).sin(), y.as_ptr(), 1, null_mut()), SandlashStatus::Ok);
                let mut x = [0.0; 4];
                assert_eq!(sandlash_filter_x(ff, x.as_mut_ptr(), 4), SandlashStatus::Ok);
                out.extend(x.map(f64::to_bits));
            }
        }
        out
    };
    let alone: Vec<Vec<u64>> = (0..4).map(run).collect();
    let together: Vec<Vec<u64>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..8).map(|i| s.spawn(move || run(i % 4))).collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (i, t) in together.iter().enumerate() {
        assert!(*t == alone[i % 4], "method {} on a thread differs", i % 4);
    }
    drop(model);
}

#[test]
fn each_method_needs_only_its_own_buffer() {
    let p = paper();
    let mut model = buffer(sandlash_model_size());
    let mm = model.as_mut_ptr() as *mut core::ffi::c_void;
    assert_eq!(unsafe { sandlash_model_init(mm, model.len() * 8, &arrays(&p)) }, SandlashStatus::Ok);
    let switched = sandlash_filter_size_for(0);
    assert_eq!((sandlash_filter_size_for(1), sandlash_filter_size_for(2)), (switched, switched));
    let ukf = sandlash_filter_size_for(3);
    assert_eq!(sandlash_filter_size_for(4), 0);
    assert_eq!(sandlash_filter_size_for(-1), 0);
    // the tracker carries the most; every size is within the header's bounds
    assert!(switched < ukf && ukf < sandlash_tracker_size() && sandlash_tracker_size() == sandlash_filter_size());
    assert!(switched <= SANDLASH_SWITCHED_FILTER_BYTES && sandlash_filter_size() <= SANDLASH_FILTER_BYTES);
    assert!(sandlash_model_size() <= SANDLASH_MODEL_BYTES);
    let (x0, p0) = ([0.5; 4], identity(4));
    let mut filter = buffer(ukf);
    let ff = filter.as_mut_ptr() as *mut core::ffi::c_void;
    unsafe {
        // an mkf in exactly its own size steps and reads; one byte less is refused
        assert_eq!(sandlash_filter_init(ff, switched - 1, mm, 0, x0.as_ptr(), 4, p0.as_ptr(), 16), SandlashStatus::BufferTooSmall);
        assert_eq!(message(), format!("filter buffer has {} bytes, expected at least {switched}", switched - 1));
        assert_eq!(sandlash_filter_init(ff, switched, mm, 0, x0.as_ptr(), 4, p0.as_ptr(), 16), SandlashStatus::Ok);
        let mut up = -1;
        assert_eq!(sandlash_filter_step(ff, mm, 1.0, [0.1].as_ptr(), 1, &mut up), SandlashStatus::Ok);
        let mut x = [0.0; 4];
        assert_eq!(sandlash_filter_x(ff, x.as_mut_ptr(), 4), SandlashStatus::Ok);
        assert!(x.iter().all(|v| v.is_finite()));
        // the ukf does not fit in an mkf's buffer, and the failed init left the mkf
        assert_eq!(sandlash_filter_init(ff, switched, mm, 3, x0.as_ptr(), 4, p0.as_ptr(), 16), SandlashStatus::BufferTooSmall);
        let mut k = 0;
        assert_eq!(sandlash_filter_dims(ff, null_mut(), null_mut(), &mut k), SandlashStatus::Ok);
        assert_eq!(k, 1);
        assert_eq!(sandlash_filter_init(ff, ukf, mm, 3, x0.as_ptr(), 4, p0.as_ptr(), 16), SandlashStatus::Ok);
        // the tracker needs its own, larger size
        let cfg = SandlashTrackConfig { theta0: [0.01, 0.03, 1.0], theta_cov0: [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 0.0],
                                        q_theta: [1e-8, 1e-8, 0.0], track_m2: 0 };
        assert_eq!(sandlash_tracker_init(ff, ukf, mm, x0.as_ptr(), 4, p0.as_ptr(), 16, &cfg), SandlashStatus::BufferTooSmall);
        // a kind the init never wrote behind a good tag is refused, not read
        let words = filter.as_mut_ptr();
        *words.add(1) = 99;
        assert_eq!(sandlash_filter_x(ff, x.as_mut_ptr(), 4), SandlashStatus::NotInitialized);
    }
}

#[test]
fn a_header_of_another_build_and_a_model_beyond_the_capacity_are_refused() {
    let (mut states, mut outputs, mut real) = (0, 0, 0);
    unsafe { sandlash_capacity(&mut states, &mut outputs, &mut real) };
    // this test runs the default build: 16 states, 4 outputs, doubles
    assert_eq!((states, outputs, real), (16, 4, 8));
    assert_eq!((SANDLASH_MAX_STATES, SANDLASH_MAX_OUTPUTS, SANDLASH_REAL_BYTES), (16, 4, 8));
    assert_eq!(sandlash_check_header(16, 4, 8), SandlashStatus::Ok);
    assert_eq!(sandlash_check_header(16, 4, 4), SandlashStatus::BuildMismatch);
    assert_eq!(message(), "the header was compiled for 16 states, 4 outputs, 4-byte reals; this library is built for 16, 4, 8-byte \
                           (define SANDLASH_MAX_STATES_16, SANDLASH_MAX_OUTPUTS_4 before including sandlash.h)");
    assert_eq!(sandlash_check_header(4, 1, 8), SandlashStatus::BuildMismatch);
    // 17 states: too large for this build, and the message says what the build holds
    let n1 = 9;
    let n2 = 8;
    let n = n1 + n2;
    let (a11, b11, c1) = (identity(n1), vec![0.0; n1], vec![1.0; n1]);
    let (a22, b22, c2) = (identity(n2), vec![1.0; n2], vec![1.0; n2]);
    let (q, r) = (identity(n), [1.0]);
    let a = SandlashModelArrays { n1, n2, p: 1, p1: 0, a11: a11.as_ptr(), b11: b11.as_ptr(), c1: c1.as_ptr(), a22: a22.as_ptr(),
                                  b22: b22.as_ptr(), cy1: null(), c2: c2.as_ptr(), offset: null(), q: q.as_ptr(), r: r.as_ptr(),
                                  m1: 1.0, m2: 1.0, d1: 0.0, d2: 0.0, v0: 0.0 };
    let mut model = buffer(sandlash_model_size());
    let mm = model.as_mut_ptr() as *mut core::ffi::c_void;
    assert_eq!(unsafe { sandlash_model_init(mm, model.len() * 8, &a) }, SandlashStatus::TooLarge);
    assert_eq!(message(), "model: n1 + n2 is 17, at most 16 is supported by this build of the library (capacity 16 states, 4 outputs)");
}
