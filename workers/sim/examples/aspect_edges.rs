//! Draws a few aspect images of an object with their edgels (red) into one PNG, to look at
//! what the aspect learner sees: `cargo run --release -p prehend-sim --example aspect_edges --
//! OBJECT OUT.png [KEY=VALUE ...]` (the keys of `[vision.learn]`).

use plotters::prelude::*;
use prehend_learn::aspect_learning::edge_params;
use prehend_learn::edgel::EdgelMap;
use prehend_protocol::kinds::vision::{AspectLearnParams, AspectObject, AspectSpec};
use prehend_sim::kinds::vision::aspect_trial::{gray, render_data_set};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let object = AspectObject::parse(args.first().map_or("cup", String::as_str))
        .ok_or_else(|| anyhow::anyhow!("objects: cup, block, mug, spray-bottle"))?;
    let out = args.get(1).map_or("aspect-edges.png", String::as_str);
    let mut learn = serde_json::to_value(AspectLearnParams::default())?;
    for kv in args.iter().skip(2) {
        let (k, v) = kv
            .split_once('=')
            .ok_or_else(|| anyhow::anyhow!("KEY=VALUE"))?;
        learn[k] = serde_json::from_str(v)?;
    }
    let learn: AspectLearnParams = serde_json::from_value(learn)?;
    let spec = AspectSpec {
        object,
        images: 200,
        size: 128,
        data_seed: 1,
        split: None,
        test_images: 1,
        seed: 1,
        learn,
    };
    let (cols, rows, scale) = (4u32, 2u32, 2u32);
    let side = spec.size * scale;
    let root = BitMapBackend::new(out, (cols * side, rows * side)).into_drawing_area();
    root.fill(&BLACK)?;
    let picks = [0usize, 30, 60, 90, 100, 130, 160, 199];
    render_data_set(&spec, |k, aspect, img| {
        let Some(slot) = picks.iter().position(|&p| p == k) else {
            return Ok(());
        };
        let map = EdgelMap::new(&gray(&img)?, &edge_params(&spec.learn)).expect("edgels");
        let (ox, oy) = ((slot as u32 % cols) * side, (slot as u32 / cols) * side);
        for y in 0..img.height {
            for x in 0..img.width {
                let v = (img.intensity_at(x, y).clamp(0.0, 1.0) * 255.0) as u8;
                let c = if map.orientation(x as usize, y as usize).is_some() {
                    RGBColor(255, 0, 0)
                } else {
                    RGBColor(v, v, v)
                };
                for s in 0..scale * scale {
                    let _ = root.draw_pixel(
                        (
                            (ox + x * scale + s % scale) as i32,
                            (oy + y * scale + s / scale) as i32,
                        ),
                        &c,
                    );
                }
            }
        }
        println!(
            "image {k}: aspect {:.2?}, {} edgels",
            aspect.as_slice(),
            map.edges().len()
        );
        Ok(())
    })?;
    root.present()?;
    Ok(())
}
