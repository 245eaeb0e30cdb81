//! Prints the per-cycle compute cost of the generator:
//! `cargo run --release -p parta-trajectory --example bench_cycle -- [n_cycles]`.

fn main() {
    let n = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(200_000);
    print!("{}", parta_trajectory::bench::cycle_costs(n));
}
