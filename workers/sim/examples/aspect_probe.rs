//! How specific sampled edgel constellations are: for chains drawn from random images of an
//! object's data set, the mean degree of match and the share of images matched above 0.8
//! and 0.9, by the angle (modulo symmetry) between an image's aspect and the source's.
//! `cargo run --release -p prehend-sim --example aspect_probe -- OBJECT IMAGES CHAINS
//! [KEY=VALUE ...]` (keys of `[vision.learn]`).

use prehend_learn::aspect_learning::{AspectImage, edge_params, symmetric_error};
use prehend_learn::edgel::{EdgelChain, EdgelMap};
use prehend_protocol::kinds::vision::{AspectLearnParams, AspectObject, AspectSpec};
use prehend_sim::kinds::vision::aspect_trial::{gray, render_data_set};
use rand::{Rng, SeedableRng};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let object = AspectObject::parse(args.first().map_or("cup", String::as_str)).ok_or("object")?;
    let images: u32 = args.get(1).map_or(Ok(600), |s| s.parse())?;
    let chains: usize = args.get(2).map_or(Ok(20), |s| s.parse())?;
    let mut learn = serde_json::to_value(AspectLearnParams::default())?;
    for kv in args.iter().skip(3) {
        let (k, v) = kv.split_once('=').ok_or("KEY=VALUE")?;
        learn[k] = serde_json::from_str(v)?;
    }
    let learn: AspectLearnParams = serde_json::from_value(learn)?;
    let spec = AspectSpec {
        object,
        images,
        size: 128,
        data_seed: 101,
        split: None,
        test_images: 1,
        seed: 1,
        learn: learn.clone(),
    };
    let mut set = Vec::new();
    render_data_set(&spec, |_, a, img| {
        let edges = EdgelMap::new(&gray(&img)?, &edge_params(&learn)).expect("edgels");
        set.push(AspectImage { aspect: *a, edges });
        Ok(())
    })?;
    let bins = [5.0, 10.0, 20.0, 40.0, 70.0, 180.1];
    let mut sums = vec![(0.0, 0.0, 0.0, 0usize); bins.len()];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    for _ in 0..chains {
        let source = rng.random_range(0..set.len());
        let Some((chain, _)) = EdgelChain::sample(
            &set[source].edges,
            learn.elements as usize,
            (learn.link_min, learn.link_max),
            &mut rng,
        ) else {
            continue;
        };
        for (i, img) in set.iter().enumerate() {
            if i == source {
                continue;
            }
            let angle =
                symmetric_error(object.symmetry(), &set[source].aspect, &img.aspect).to_degrees();
            let b = bins
                .iter()
                .position(|&b| angle < b)
                .unwrap_or(bins.len() - 1);
            let d = chain.degree(&img.edges).0;
            sums[b].0 += d;
            sums[b].1 += f64::from(u8::from(d > 0.8));
            sums[b].2 += f64::from(u8::from(d > 0.9));
            sums[b].3 += 1;
        }
    }
    let mut lo = 0.0;
    for (b, (d, m8, m9, n)) in bins.iter().zip(sums) {
        let n = n.max(1) as f64;
        println!(
            "{lo:5.0}–{b:5.0}°: mean degree {:.3}, > 0.8 {:.3}, > 0.9 {:.3} ({n} pairs)",
            d / n,
            m8 / n,
            m9 / n
        );
        lo = *b;
    }
    Ok(())
}
