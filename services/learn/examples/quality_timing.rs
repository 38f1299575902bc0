//! Rough timing of μ₀ and Ferrari–Canny for 3 contacts (prints per-call times and their ratio to
//! one ε evaluation measured in the same run).
use nalgebra::Vector3;
use prehend_learn::Contact;
use prehend_learn::quality::{ferrari_canny, mu0};
use prehend_learn::wrench::epsilon;
use std::time::Instant;

fn main() {
    let cs: Vec<Contact> = (0..3)
        .map(|i| {
            let th = std::f64::consts::TAU * i as f64 / 3.0;
            let out = Vector3::new(th.cos(), th.sin(), 0.1 * i as f64);
            Contact::new(out * 0.04, -out + Vector3::new(0.0, 0.0, 0.3)).unwrap()
        })
        .collect();
    let c = Vector3::zeros();
    let t = Instant::now();
    let mut acc = 0.0;
    for _ in 0..100_000 {
        acc += epsilon(std::hint::black_box(&cs), &c);
    }
    let eps_ns = t.elapsed().as_secs_f64() / 1e5 * 1e9;
    let t = Instant::now();
    let n = 20;
    for _ in 0..n {
        acc += mu0(std::hint::black_box(&cs), &c);
    }
    let mu_ms = t.elapsed().as_secs_f64() / n as f64 * 1e3;
    println!(
        "mu0 = {}: {mu_ms:.3} ms per call ({:.0} x epsilon)",
        mu0(&cs, &c),
        mu_ms * 1e6 / eps_ns
    );
    for edges in [4, 6, 8] {
        let t = Instant::now();
        let q = ferrari_canny(&cs, &c, 0.5, edges);
        let ms = t.elapsed().as_secs_f64() * 1e3;
        println!("ferrari_canny(mu 0.5, {edges} edges) = {q:.5}: {ms:.3} ms");
    }
    std::hint::black_box(acc);
}
