//! reflex's whole command line with the IMU driver added to its roles: `reflex-imu launch
//! graphs/imu-role.toml`, `reflex-imu roles`, `reflex-imu types --python`, and so on. The
//! binary re-executes itself as every node of a graph, built-in or not.

fn main() -> std::process::ExitCode {
    let mut registry = reflex::builtin_registry();
    registry.role(reflex_runtime::role::RoleSpec::of::<
        reflex_example_imu::ImuDriver,
    >());
    reflex::main(registry)
}
