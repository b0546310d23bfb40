//! Native entry of the client: loads a model document and plays a gaze sweep through it on the CPU, printing
//! what moves (the renderer arrives with the client issue).

use anyhow::{Context, Result, bail};
use gazeskin_client::ModelPlayer;
use gazeskin_shared::{Eye, Gaze, fick};

fn main() -> Result<()> {
    let Some(path) = std::env::args().nth(1) else {
        bail!("usage: gazeskin-client MODEL.gzm (a model written by `gazeskin fit`)");
    };
    let bytes = std::fs::read(&path).with_context(|| format!("cannot read {path}"))?;
    let mut player = ModelPlayer::from_bytes(&bytes).with_context(|| format!("{path} is not a usable model"))?;
    let rest = player.frame(&Gaze::ZERO).1.to_vec();
    println!(
        "{}: {} vertices, {} components",
        player.model().name,
        rest.len() / 2,
        player.model().reduced.n_components()
    );
    for v_deg in [-25.0f32, -10.0, 0.0, 10.0, 25.0] {
        let mut g = Gaze::ZERO;
        let v = v_deg.to_radians();
        for eye in Eye::BOTH {
            g.set_fick_radians(eye, 0.0, v, fick::listing_torsion(0.0, v));
        }
        let aperture = player.model().aperture.clone();
        aperture.apply(&mut g, [1.0, 1.0]);
        let (_, u) = player.frame(&g);
        let max_shift = u
            .chunks_exact(2)
            .zip(rest.chunks_exact(2))
            .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt())
            .fold(0.0f32, f32::max);
        println!(
            "vertical gaze {v_deg:+5.1} deg: apertures {:.2} / {:.2} mm, largest skin shift {max_shift:.2} mm",
            g.upper_aperture_mm(Eye::Left),
            g.lower_aperture_mm(Eye::Left)
        );
    }
    Ok(())
}
