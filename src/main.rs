//! `reflex`: launch, supervise and inspect process graphs of the built-in roles.

fn main() -> std::process::ExitCode {
    reflex::main(reflex::builtin_registry())
}
