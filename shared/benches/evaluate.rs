//! Benchmark of per-frame CPU evaluation (reduced and full paths) beside the memory-bandwidth floor.
//!
//! Run: `cargo bench -p gazeskin-shared --bench evaluate` (one core; prints a table). The floor is the bytes a
//! frame must touch (matrices and vectors read, u written) divided by a read bandwidth measured here, both
//! for memory (a 256 MiB stream) and for a buffer the size of the frame's working set (cache-resident, which
//! is where a 1,000-vertex model lives between frames). A counting allocator checks there is no allocation
//! per frame.

#![allow(unsafe_code)] // the counting global allocator below; it only delegates to `System`

use std::alloc::{GlobalAlloc, Layout, System};
use std::hint::black_box;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use gazeskin_shared::{Gaze, synthetic};

struct Counting;

static ALLOCS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: delegates every call to the system allocator unchanged; the counter has no effect on memory.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Median seconds per call of `f`, from `batches` batches of `per_batch` calls.
fn median_seconds(batches: usize, per_batch: usize, mut f: impl FnMut()) -> f64 {
    let mut times: Vec<f64> = (0..batches)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..per_batch {
                f();
            }
            t.elapsed().as_secs_f64() / per_batch as f64
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times[times.len() / 2]
}

/// Read bandwidth (bytes/s) summing a buffer of `bytes`, median of repeated passes.
fn read_bandwidth(bytes: usize) -> f64 {
    let buf: Vec<f32> = (0..bytes / 4).map(|i| i as f32).collect();
    let passes = (256 << 20) / bytes.max(1);
    let t = median_seconds(9, passes.clamp(1, 100_000), || {
        // Eight independent sums so the adds are not a latency chain; vectorizes.
        let mut acc = [0.0f32; 8];
        for c in buf.chunks_exact(8) {
            for k in 0..8 {
                acc[k] += c[k];
            }
        }
        black_box(acc);
    });
    bytes as f64 / t
}

fn gaze(i: usize) -> Gaze {
    let mut g = Gaze::ZERO;
    for (j, v) in g.0.iter_mut().enumerate() {
        *v = synthetic::hash_unit(i as u64, j as u64) * 0.4;
    }
    g
}

fn main() {
    let dram = read_bandwidth(256 << 20);
    println!("read bandwidth, 256 MiB stream: {:.1} GB/s", dram / 1e9);
    println!();
    println!(
        "| path | vertices | k or n_l | bytes/frame | median us/frame | floor us (memory) | floor us (cache) | x memory floor | x cache floor | allocs/frame |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    for n in [1000usize, 25_000] {
        // k = 7: what the fit of the default virtual actor keeps at 99.5 % explained variance (its fit report);
        // 19 control points per lid as the actor captures.
        let model = synthetic::model(n, 7, 19, 42);
        let reduced = model.reduced_evaluator();
        let full = model.full_evaluator().expect("synthetic models carry the full part");
        let k = reduced.n_components();
        let n_u = reduced.n_u();
        let n_l = full.n_skin_inputs();
        let gazes: Vec<Gaze> = (0..64).map(gaze).collect();

        let mut e = vec![0.0f32; k];
        let mut u = vec![0.0f32; n_u];
        let mut l = vec![0.0f32; n_l];
        // Bytes: W and g, U and u0 read, u written (reduced); L, l0, g, M, u_c read, l and u written (full).
        let reduced_bytes = 4 * (k * 16 + 16 + n_u * k + n_u + n_u);
        let full_bytes = 4 * (n_l * 16 + n_l + 16 + n_u * n_l + n_u + n_l + n_u);
        for (name, bytes, inner) in [("reduced", reduced_bytes, k), ("full", full_bytes, n_l)] {
            let mut frame = 0usize;
            let per_batch = (20_000_000 / bytes).clamp(1, 20_000);
            let t = median_seconds(15, per_batch, || {
                let g = &gazes[frame % gazes.len()];
                frame += 1;
                if name == "reduced" {
                    reduced.positions_into(g, &mut e, &mut u).expect("buffer sizes match");
                } else {
                    full.positions_into(g, &mut l, &mut u).expect("buffer sizes match");
                }
                black_box(&u);
            });
            // Allocation check on its own loop, so the timing harness's own bookkeeping is not counted.
            let before = ALLOCS.load(Ordering::Relaxed);
            for g in &gazes {
                if name == "reduced" {
                    reduced.positions_into(g, &mut e, &mut u).expect("buffer sizes match");
                } else {
                    full.positions_into(g, &mut l, &mut u).expect("buffer sizes match");
                }
            }
            let allocs = (ALLOCS.load(Ordering::Relaxed) - before) as f64 / gazes.len() as f64;
            let cache = read_bandwidth(bytes.next_power_of_two().max(4096));
            let floor_mem = bytes as f64 / dram;
            let floor_cache = bytes as f64 / cache;
            println!(
                "| {name} | {n} | {inner} | {bytes} | {:.3} | {:.3} | {:.3} | {:.2} | {:.2} | {allocs:.3} |",
                t * 1e6,
                floor_mem * 1e6,
                floor_cache * 1e6,
                t / floor_mem,
                t / floor_cache,
            );
        }
    }
    println!();
    println!("paper, Table 2: whole GPU animation overhead 127 us/frame; target: reduced path, 1000 vertices, < 5 us");
}
