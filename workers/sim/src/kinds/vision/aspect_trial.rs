//! One aspect-recognition item (seed 004, part A): render the object's data set, hold out a
//! split's test images, learn by the filtered and the unfiltered method, and score both and a
//! random guess on the test images.

use nalgebra::Vector3;
use prehend_learn::aspect_learning::{
    AspectImage, Learned, edge_params, random_aspect, run_method, symmetric_error, to_model,
};
use prehend_learn::edgel::EdgelMap;
use prehend_learn::steerable::Gray;
use prehend_protocol::kinds::vision::{
    AspectOutcome, AspectSpec, Drawing, MAX_DRAWINGS, MAX_DRAWN_EDGELS, MethodResult,
};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::TrialError;
use crate::camera::Image;
use crate::kinds::vision::aspect::{AspectCamera, aspect_scene, aspects, render_aspect};

/// The data set's images and their aspects: image k depends on the data seed and k only, so
/// every split of an object (on any worker) sees the same images.
pub fn render_data_set(
    spec: &AspectSpec,
    mut each: impl FnMut(usize, &Vector3<f64>, Image) -> Result<(), TrialError>,
) -> Result<(), TrialError> {
    let scene = aspect_scene(spec.object.family(), spec.object.params())?;
    let cam = AspectCamera {
        size: spec.size,
        ..AspectCamera::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(spec.data_seed);
    for (k, (aspect, roll)) in aspects(spec.images as usize, &mut rng).iter().enumerate() {
        let mut image_rng = ChaCha8Rng::seed_from_u64(spec.data_seed ^ (k as u64 + 1) << 20);
        let img = render_aspect(&scene, &cam, aspect, *roll, &mut image_rng)?;
        each(k, aspect, img)?;
    }
    Ok(())
}

/// An image's intensities as the learner's grey image.
pub fn gray(img: &Image) -> Result<Gray, TrialError> {
    Gray::new(
        img.width as usize,
        img.height as usize,
        img.intensity.clone(),
    )
    .map_err(|e| TrialError::InvalidSpec(e.to_string()))
}

/// The split's (train, test) image indices: `test_images` drawn by the split's seed.
pub fn split(spec: &AspectSpec) -> (Vec<usize>, Vec<usize>) {
    let mut order: Vec<usize> = (0..spec.images as usize).collect();
    if spec.split.is_none() {
        return (order, Vec::new());
    }
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(spec.seed));
    let test = order[..spec.test_images as usize].to_vec();
    let mut train = order[spec.test_images as usize..].to_vec();
    train.sort_unstable();
    (train, test)
}

pub fn run(spec: &AspectSpec) -> Result<AspectOutcome, TrialError> {
    spec.validate().map_err(TrialError::InvalidSpec)?;
    let edges = edge_params(&spec.learn);
    let mut images = Vec::with_capacity(spec.images as usize);
    render_data_set(spec, |_, aspect, img| {
        let map = EdgelMap::new(&gray(&img)?, &edges)
            .map_err(|e| TrialError::InvalidSpec(e.to_string()))?;
        images.push(AspectImage {
            aspect: *aspect,
            edges: map,
        });
        Ok(())
    })?;
    let (train, test) = split(spec);
    let sets = (train.as_slice(), test.as_slice());
    let (model, filtered) =
        run_method(&images, sets, spec.object, &spec.learn, true, spec.seed ^ 1);
    // The model item only trains the served (filtered) model.
    let unfiltered = if spec.split.is_some() {
        run_method(
            &images,
            sets,
            spec.object,
            &spec.learn,
            false,
            spec.seed ^ 2,
        )
        .1
    } else {
        MethodResult::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed ^ 3);
    let random = test
        .iter()
        .map(|&i| {
            symmetric_error(
                spec.object.symmetry(),
                &images[i].aspect,
                &random_aspect(&mut rng),
            )
            .to_degrees()
        })
        .collect();
    let whole = spec.split.is_none();
    let drawings = if whole {
        drawings(spec, &images, &model)
    } else {
        Vec::new()
    };
    Ok(AspectOutcome {
        filtered,
        unfiltered,
        random,
        model: whole.then(|| to_model(spec.object, spec.size, &spec.learn, &model)),
        drawings,
    })
}

/// The first constellations of the model on their source images' edgels.
fn drawings(spec: &AspectSpec, images: &[AspectImage], model: &[Learned]) -> Vec<Drawing> {
    let px = |&(x, y): &(usize, usize)| [x as u16, y as u16];
    model
        .iter()
        .enumerate()
        .take(MAX_DRAWINGS)
        .map(|(k, l)| {
            let image = &images[l.source as usize];
            Drawing {
                chain: k as u32,
                source: l.source,
                aspect: [image.aspect.x, image.aspect.y, image.aspect.z],
                size: spec.size,
                edgels: image
                    .edges
                    .edges()
                    .iter()
                    .take(MAX_DRAWN_EDGELS)
                    .map(|&(x, y)| [x, y])
                    .collect(),
                elements: l.pixels.iter().map(px).collect(),
            }
        })
        .collect()
}

impl crate::Simulate for prehend_protocol::kinds::vision::AspectSpec {
    fn simulate(&self, _: &dyn crate::Models) -> Result<Self::Outcome, crate::TrialError> {
        run(self)
    }
}
