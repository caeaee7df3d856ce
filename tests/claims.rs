//! Temporary driver (being written).
use std::path::PathBuf;
use tether_dae::reproduce;

#[test]
#[ignore]
fn reproduce_into_env_dir() {
    let out = PathBuf::from(std::env::var("REPRO_OUT").unwrap_or("/tmp/repro".into()));
    let quick = std::env::var("REPRO_FULL").is_err();
    let s = reproduce::run(&out, quick, false).unwrap();
    eprintln!("{} s, failures {:?}", s.wall_time, s.failures);
}
