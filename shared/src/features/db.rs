//! librosa's `power_to_db` with its defaults (`ref = 1.0`, `amin = 1e-10`, `top_db = 80`).
//!
//! [`power_to_db_in_place`] converts a whole matrix or series at once, because the `top_db`
//! floor is relative to the maximum over **all** values given (one global value per clip).

/// Smallest power librosa lets through `log10` (-100 dB).
pub const AMIN_POWER: f64 = 1e-10;
/// Dynamic range kept below the maximum (dB).
pub const TOP_DB: f64 = 80.0;

/// Power to dB: `10 log10(max(AMIN_POWER, p))`, then every value is raised to at least
/// `max - TOP_DB`, the maximum taken over the whole slice. An empty slice is left as is.
pub fn power_to_db_in_place(values: &mut [f64]) {
    let mut max_db = f64::NEG_INFINITY;
    for v in values.iter_mut() {
        *v = 10.0 * v.max(AMIN_POWER).log10();
        max_db = max_db.max(*v);
    }
    let floor_db = max_db - TOP_DB;
    for v in values.iter_mut() {
        *v = v.max(floor_db);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_power_is_zero_db_and_amin_floors_silence() {
        let mut sut = [1.0, 0.0];
        power_to_db_in_place(&mut sut);
        // Max 0 dB, so the 80 dB floor (-80) lies above the amin floor (-100).
        assert_eq!(sut, [0.0, -80.0]);
    }

    #[test]
    fn floor_is_global_over_the_slice() {
        let mut sut = [1e-2, 1e-9, 1e-11];
        power_to_db_in_place(&mut sut);
        assert!((sut[0] + 20.0).abs() < 1e-12);
        assert!((sut[1] + 90.0).abs() < 1e-9);
        assert!((sut[2] + 100.0).abs() < 1e-9);
        let mut loud = [1.0, 1e-9];
        power_to_db_in_place(&mut loud);
        assert_eq!(loud[1], -80.0);
    }
}
