//! Tuning runs of the aspect-recognition item (seed 004, part A) outside the coordinator:
//! `cargo run --release -p prehend-sim --example aspect_rates -- OBJECT IMAGES SPLITS DATA_SEED
//! [KEY=VALUE ...]`, the keys those of `[vision.learn]` (docs/vision.md). Prints, per split,
//! each method's coverage of the test images and mean error modulo symmetry.

use std::time::Instant;

use prehend_protocol::kinds::vision::{AspectLearnParams, AspectObject, AspectSpec};
use prehend_sim::kinds::vision::aspect_trial;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let object = AspectObject::parse(args.first().map_or("cup", String::as_str))
        .ok_or("objects: cup, block, mug, spray-bottle")?;
    let images: u32 = args.get(1).map_or(Ok(600), |s| s.parse())?;
    let splits: u32 = args.get(2).map_or(Ok(1), |s| s.parse())?;
    let data_seed: u64 = args.get(3).map_or(Ok(1), |s| s.parse())?;
    let mut learn = serde_json::to_value(AspectLearnParams::default())?;
    for kv in args.iter().skip(4) {
        let (k, v) = kv.split_once('=').ok_or("KEY=VALUE")?;
        learn[k] = serde_json::from_str(v)?;
    }
    let learn: AspectLearnParams = serde_json::from_value(learn)?;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    for split in 0..splits {
        let spec = AspectSpec {
            object,
            images,
            size: 128,
            data_seed,
            split: Some(split),
            test_images: 100.min(images / 4),
            seed: data_seed * 1000 + u64::from(split),
            learn: learn.clone(),
        };
        let t = Instant::now();
        let o = aspect_trial::run(&spec)?;
        for (name, m) in [("filtered", &o.filtered), ("unfiltered", &o.unfiltered)] {
            let e: Vec<f64> = m.errors.iter().flatten().copied().collect();
            println!(
                "{} split {split} {name:>10}: covered {:3}/{} mean {:5.1}° | {} constellations of {} sampled (refused {} robust, {} discr., {} fit), training coverage {:.2}",
                object.name(),
                e.len(),
                m.errors.len(),
                mean(&e),
                m.constellations,
                m.sampled,
                m.refused_robust,
                m.refused_discriminative,
                m.refused_fit,
                m.training_coverage
            );
        }
        println!(
            "{} split {split}     random: mean {:5.1}° ({:.1} s)",
            object.name(),
            mean(&o.random),
            t.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
