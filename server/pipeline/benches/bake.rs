//! Bake benchmark: the skull depth map of the default virtual actor at 256, 512 and 1024 texels square, on 1
//! and 2 threads, printed as a markdown table; writes the projected skull points for `bench/bake_peers.py`.
//!
//! Run with `cargo bench -p gazeskin-pipeline --bench bake`. Timings are medians of a few runs of the whole
//! `bake_skull_depth` call (validation, projection, triangulation, the natural-neighbour scan and the 16-bit
//! quantization); nothing is asserted about them. Outputs under `bench/out/` (gitignored):
//! `skull_points.csv` (u_x, u_y, depth of every skull vertex, with the map's domain and resolution in `#`
//! lines) and `skull_depth_64.csv` / `skull_depth_128.csv` (our depths at those resolutions, row-major, row 0
//! at the top) for the peers' cross-check.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use gazeskin_pipeline::bake::{BakeConfig, bake_skull_depth, bake_skull_normal, bake_textures, skull_domain};
use gazeskin_pipeline::capture::actor::{ActorConfig, VirtualActor};
use gazeskin_pipeline::fit::{FitConfig, fit};
use glam::Vec3;

/// Runs `f` `runs` times and returns the median wall-clock time.
fn median_time<T>(runs: usize, mut f: impl FnMut() -> T) -> Duration {
    let mut times: Vec<Duration> = (0..runs)
        .map(|_| {
            let t = Instant::now();
            std::hint::black_box(f());
            t.elapsed()
        })
        .collect();
    times.sort();
    times[times.len() / 2]
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let actor = VirtualActor::new(ActorConfig::default())?;
    let capture = actor.capture();
    let t = Instant::now();
    let model = fit(&capture, &FitConfig::default())?;
    let fit_time = t.elapsed();
    let (lo, hi) = skull_domain(&model);
    let (camera, skull) = (&capture.camera, &capture.skull);
    let n_points = skull.positions_mm.len() / 3;
    let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    println!("# Skull depth bake (natural neighbour, spade), default virtual actor");
    println!();
    println!(
        "{n_points} skull vertices, domain u in [{:.2}, {:.2}] x [{:.2}, {:.2}] mm, {cores} cores available; \
         (the fit that gives the domain took {:.0} ms)",
        lo[0],
        hi[0],
        lo[1],
        hi[1],
        ms(fit_time)
    );
    println!();
    println!("| resolution | threads | points | texels | runs | median ms | wall ns per texel |");
    println!("| ---: | ---: | ---: | ---: | ---: | ---: | ---: |");
    for resolution in [256u32, 512, 1024] {
        for threads in [1usize, 2] {
            let runs = if resolution == 1024 { 5 } else { 9 };
            let d = median_time(runs, || bake_skull_depth(camera, skull, lo, hi, resolution, threads).unwrap());
            let texels = resolution as u64 * resolution as u64;
            println!(
                "| {resolution} | {threads} | {n_points} | {texels} | {runs} | {:.1} | {:.0} |",
                ms(d),
                d.as_secs_f64() * 1e9 / texels as f64
            );
        }
    }
    println!();
    let d = median_time(3, || bake_skull_normal(camera, skull, lo, hi, 1024, 2).unwrap());
    println!("skull normal map alone, 1024, 2 threads: {:.1} ms (median of 3)", ms(d));
    let d = median_time(3, || bake_textures(&model, &BakeConfig::default()).unwrap());
    let sizes: Vec<String> = bake_textures(&model, &BakeConfig::default())?
        .iter()
        .map(|t| format!("{} {} kB", t.info.kind.file_name(), t.png.len() / 1024))
        .collect();
    println!(
        "bake_textures with BakeConfig::default() (depth + normal in one scan, two 256 globe maps, PNG \
         encoding): {:.1} ms (median of 3); {}",
        ms(d),
        sizes.join(", ")
    );

    let out = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../bench/out");
    std::fs::create_dir_all(&out)?;
    let out = out.canonicalize()?;
    let mut csv = String::new();
    writeln!(csv, "# skull vertices of the default virtual actor projected by its modeling camera")?;
    writeln!(csv, "# domain_min {} {}", lo[0], lo[1])?;
    writeln!(csv, "# domain_max {} {}", hi[0], hi[1])?;
    writeln!(csv, "# resolution 1024")?;
    writeln!(csv, "u_x,u_y,depth")?;
    for x in skull.positions_mm.chunks_exact(3) {
        let (u, depth) = camera.project(Vec3::new(x[0], x[1], x[2]));
        writeln!(csv, "{},{},{}", u.x, u.y, depth)?;
    }
    let points = out.join("skull_points.csv");
    std::fs::write(&points, csv)?;
    for resolution in [64u32, 128] {
        let (info, raw) = bake_skull_depth(camera, skull, lo, hi, resolution, 2)?;
        let mut csv = format!("# our skull depth at {resolution} x {resolution}, row-major, row 0 at the top\ndepth\n");
        for p in raw {
            writeln!(csv, "{}", info.value_of(p))?;
        }
        std::fs::write(out.join(format!("skull_depth_{resolution}.csv")), csv)?;
    }
    println!();
    println!("wrote {} and skull_depth_{{64,128}}.csv beside it", points.display());
    Ok(())
}
