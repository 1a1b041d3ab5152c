//! PostgreSQL tests run when `DATABASE_URL` is set at build time and are listed as
//! ignored otherwise (`flapfarm_tests::both_backends!` reads the `pg_tests` cfg).

fn main() {
    println!("cargo::rerun-if-env-changed=DATABASE_URL");
    if std::env::var("DATABASE_URL").is_ok_and(|u| !u.is_empty()) {
        println!("cargo::rustc-cfg=pg_tests");
    }
}
