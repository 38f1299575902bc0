//! `prehend aspect-image` and `prehend prism-image`: one of seed 004's aspect images, or one
//! of the prisms of the vision experiment's part (a), rendered to a grey PNG: the inputs the
//! `aspect` and `orientation` policies take (dashboards/examples/query_aspect.py and
//! query_orientation.py send one).

use std::path::Path;

use anyhow::{Context, bail};
use nalgebra::Vector3;
use prehend_protocol::kinds::vision::AspectObject;
use prehend_protocol::kinds::vision::{FAMILIES, PrismView, image_seed};
use prehend_sim::camera::Image;
use prehend_sim::kinds::vision::aspect::{AspectCamera, aspect_scene, render_aspect};
use rand::SeedableRng;

pub fn write(
    object: &str,
    aspect: &str,
    roll: f64,
    size: u32,
    seed: u64,
    out: &Path,
) -> anyhow::Result<i32> {
    let Some(object) = AspectObject::parse(object) else {
        bail!("unknown object '{object}'; objects: cup, block, mug, spray-bottle");
    };
    let parts: Vec<f64> = aspect
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--aspect '{aspect}' is not three numbers x,y,z"))?;
    let [x, y, z] = parts[..] else {
        bail!("--aspect '{aspect}' is not three numbers x,y,z");
    };
    let a = Vector3::new(x, y, z);
    if !(a.norm() > 1e-9 && a.iter().all(|v| v.is_finite())) {
        bail!("--aspect must be a finite, non-zero direction x,y,z");
    }
    if !(32..=512).contains(&size) {
        bail!("--size must be 32 to 512 pixels");
    }
    let scene = aspect_scene(object.family(), object.params())?;
    let cam = AspectCamera {
        size,
        ..AspectCamera::default()
    };
    let img = render_aspect(
        &scene,
        &cam,
        &a.normalize(),
        roll,
        &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed),
    )?;
    write_png(&img, out)?;
    let n = a.normalize();
    println!(
        "{}: {} seen from ({:.4}, {:.4}, {:.4}), roll {roll}",
        out.display(),
        object.name(),
        n.x,
        n.y,
        n.z
    );
    Ok(0)
}

fn write_png(img: &Image, out: &Path) -> anyhow::Result<()> {
    let file = std::fs::File::create(out).with_context(|| format!("creating {}", out.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), img.width, img.height);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    let data: Vec<u8> = img
        .intensity
        .iter()
        .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect();
    enc.write_header()?.write_image_data(&data)?;
    Ok(())
}

/// A prism drawn by `seed` as a data item of the vision experiment's part (a) draws it, seen
/// from above as its learner sees it.
pub fn write_prism(family: &str, seed: u64, size: u32, out: &Path) -> anyhow::Result<i32> {
    let Some(family) = FAMILIES.into_iter().find(|f| f.as_str() == family) else {
        bail!("unknown prism family '{family}'; families: rect-prism, tri-prism");
    };
    let (lo, hi) = prehend_protocol::kinds::vision::SIZE_RANGE;
    if !(lo..=hi).contains(&size) {
        bail!("--size must be {lo} to {hi} pixels");
    }
    let (params, pose) = prehend_sim::kinds::vision::view_grasps::draw(family, seed)?;
    let view = PrismView {
        family,
        params,
        yaw: pose.yaw,
        seed: image_seed(seed),
    };
    let img = prehend_sim::kinds::vision::view_grasps::render(&view, size)?;
    write_png(&img, out)?;
    println!(
        "{}: {} {:?}, yaw {:.4} rad",
        out.display(),
        family.as_str(),
        view.params,
        view.yaw
    );
    Ok(0)
}
