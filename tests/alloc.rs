//! The reference evaluator allocates nothing per frame (a counting global allocator, per thread).

#![allow(unsafe_code)] // the counting global allocator below; it only delegates to `System`

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use gazeskin_shared::{Gaze, synthetic};

struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

// SAFETY: every call is delegated to the system allocator unchanged; the thread-local counter (const
// initialised, so touching it never allocates) has no effect on memory.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_during(f: impl FnOnce()) -> usize {
    let before = ALLOCS.with(|c| c.get());
    f();
    ALLOCS.with(|c| c.get()) - before
}

#[test]
fn evaluating_frames_allocates_nothing() {
    let model = synthetic::model(1000, 6, 19, 9);
    let reduced = model.reduced_evaluator();
    let full = model.full_evaluator().unwrap();
    let mut e = vec![0.0; reduced.n_components()];
    let mut u = vec![0.0; reduced.n_u()];
    let mut l = vec![0.0; full.n_skin_inputs()];
    let mut g = Gaze::ZERO;
    let n = allocations_during(|| {
        for i in 0..100 {
            g.0[i % 16] = i as f32 * 0.01;
            reduced.positions_into(&g, &mut e, &mut u).unwrap();
            full.positions_into(&g, &mut l, &mut u).unwrap();
            model.aperture.apply(&mut g, [1.0, 0.5]);
        }
    });
    assert_eq!(n, 0, "{n} allocations in 100 frames");
    // The counter works: a convenience form that returns a new Vec is counted.
    assert!(allocations_during(|| drop(reduced.positions(&g))) >= 1);
}
