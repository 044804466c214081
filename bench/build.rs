//! Adds an rpath to the libtorch libraries (see `acrnav-build`).
fn main() {
    acrnav_build::libtorch_rpath();
}
