//! The IMU driver as a binary of its own: a graph runs it as an `exec` node with
//! `describe = true` (see `graphs/imu-exec.toml`), and reflex's launcher checks, remaps and
//! records it like a built-in role.

fn main() -> std::process::ExitCode {
    reflex_runtime::exec::main::<reflex_example_imu::ImuDriver>()
}
