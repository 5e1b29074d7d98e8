//! The subcommands' logic behind `main.rs`: [`devices`] (what is plugged in), [`record`] (a
//! reference tap from the microphone) and [`device_spec`] (the `--hand`/`--audio` values).

pub mod device_spec;
pub mod devices;
pub mod record;
