//! Settings of the simulated world (`sim.*`): [`SimSettings`] and its sections.
//!
//! Every physical quantity that domain randomisation may vary is a [`Span`]: a `nominal` value
//! and the `[min, max]` range it is drawn from. With `randomize = true` and `draw_rig = true`
//! each span is drawn uniformly per session (run); otherwise every span takes its nominal value.
//! With `randomize = true` (the default) a few quantities are re-drawn per episode around the
//! session value (the `*_episode_*` fields). Stochastic *events* (transients, dropouts, clicks, mains hum) happen at their
//! configured rates in both cases; [`SimSettings::paper`] also sets those rates to zero.
//!
//! Sections: [`FingerSim`] (joint, controller, sensors, latencies), [`ContactSim`] (impact
//! physics), [`PadSim`] (modal resonators), [`RoomSim`], [`MicSim`] (recorder chain and input
//! latency), [`AmbienceSim`] (room floor, tonal lines, hum, transients), [`MotorSim`]
//! (actuator noise) and [`FaultSim`] (recorder faults). Numbers and their sources are in
//! `sim-spec.md`; units are in the field names.

use serde::{Deserialize, Serialize};

use super::{ConfigError, SAFE_ANGLE_MIN_RAD, check_range};

/// A randomised quantity: its nominal value and the range a session draws it from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Span {
    /// Value used when randomisation is off.
    pub nominal: f64,
    /// Lower end of the uniform draw.
    pub min: f64,
    /// Upper end of the uniform draw.
    pub max: f64,
}

impl Span {
    /// A span from `min` to `max` around `nominal`.
    pub const fn new(nominal: f64, min: f64, max: f64) -> Self {
        Self { nominal, min, max }
    }

    /// A span that is always `value`.
    pub const fn fixed(value: f64) -> Self {
        Self::new(value, value, value)
    }

    /// Checks `lo <= min <= nominal <= max <= hi`, naming `key.min`, `key.nominal`, `key.max`.
    pub fn validate(&self, key: &str, lo: f64, hi: f64) -> Result<(), ConfigError> {
        check_range(&format!("{key}.min"), self.min, lo, hi)?;
        check_range(&format!("{key}.max"), self.max, self.min, hi)?;
        check_range(&format!("{key}.nominal"), self.nominal, self.min, self.max)
    }
}

/// One resonant mode of the pad.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModeSim {
    /// Centre frequency (Hz).
    pub freq_hz: f64,
    /// Ring amplitude relative to the 768/830 Hz modes for the nominal human pulse (dB). The
    /// defaults start from the spec's measured peak levels and are tuned so the scripted robot
    /// tap's band energies match the human references (`rt-controller calibrate`).
    pub level_db: f64,
    /// Free decay time to -60 dB (ms).
    pub t60_ms: f64,
}

/// The joint, its position controller, sensors and link latencies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FingerSim {
    /// Pad surface angle (rad): where the fingertip meets the pad.
    pub pad_angle_rad: Span,
    /// Standard deviation of the pad angle's drift per episode (rad).
    pub pad_drift_episode_rad: f64,
    /// Angle the finger is put back to by `begin_episode` (rad).
    pub rest_angle_rad: f64,
    /// Scale of the fingertip lever `r_eff(theta)` (dimensionless).
    pub lever_scale: Span,
    /// Share of the tip speed normal to the pad (dimensionless).
    pub align: Span,
    /// Position-controller time constant `tau_p` (ms).
    pub tau_p_ms: Span,
    /// Motor lag `tau_m` (ms).
    pub tau_m_ms: Span,
    /// Controller deadband on the position error (deg).
    pub deadband_deg: Span,
    /// Top joint speed (rad/s); never above the URDF's 8.07. Drawn within 6 % of it: the data
    /// sheet's speed is a specification, and a hand 20 % slower is out of it.
    pub max_speed_rad_s: Span,
    /// Relative spread of `tau_p`, `tau_m`, deadband and top speed per episode (fraction).
    pub dynamics_episode_frac: f64,
    /// Command latency, host write to joint reaction (ms).
    pub command_latency_ms: Span,
    /// Feedback latency, joint measurement to host read (ms).
    pub feedback_latency_ms: Span,
    /// Standard deviation of the angle sensor noise (deg).
    pub position_noise_deg: Span,
    /// Standard deviation of the velocity sensor noise (rad/s).
    pub velocity_noise_rad_s: f64,
    /// Position error beyond which a pressed finger declares a stall (deg).
    pub stall_error_deg: Span,
    /// How long the pressed finger must exceed the stall error before halting (ms).
    pub stall_time_ms: Span,
    /// Static indentation of the pad under a full press (rad).
    pub indent_rad: f64,
}

impl Default for FingerSim {
    fn default() -> Self {
        Self {
            pad_angle_rad: Span::new(0.675, 0.40, 0.95),
            pad_drift_episode_rad: 0.005,
            rest_angle_rad: SAFE_ANGLE_MIN_RAD,
            lever_scale: Span::new(1.0, 0.9, 1.1),
            align: Span::new(0.85, 0.7, 1.0),
            tau_p_ms: Span::new(30.0, 15.0, 60.0),
            tau_m_ms: Span::new(8.0, 3.0, 15.0),
            deadband_deg: Span::new(0.3, 0.0, 1.0),
            max_speed_rad_s: Span::new(8.07, 7.6, 8.07),
            dynamics_episode_frac: 0.05,
            command_latency_ms: Span::new(2.0, 1.0, 5.0),
            feedback_latency_ms: Span::new(3.0, 1.0, 16.0),
            position_noise_deg: Span::new(0.1, 0.05, 0.2),
            velocity_noise_rad_s: 0.02,
            stall_error_deg: Span::new(3.5, 2.0, 5.0),
            stall_time_ms: Span::new(10.0, 5.0, 20.0),
            indent_rad: 0.015,
        }
    }
}

/// The fingertip-pad impact.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContactSim {
    /// Contact time at a 0.5 m/s normal tip speed (ms); it scales as `v^-1/5`. It also stands
    /// for the effective mass (Hertz: `T_c ∝ m^2/5`). Drawn up to 4 ms: 6 ms is the half-space
    /// bound, which thin silicone and rubber layers shorten, and the real taps' spectra imply
    /// pulses of 3 ms or less.
    pub contact_time_ms: Span,
    /// Share of the force pulse spent rising (fraction).
    pub rise_fraction: Span,
    /// Exponent of peak loudness against normal tip speed.
    pub loudness_exponent: Span,
    /// Joint restitution `e_j` at an impact.
    pub restitution: Span,
    /// Gear backlash that bounds a rebound (deg).
    pub backlash_deg: Span,
    /// Normal tip speed below which a contact is quasi-static and silent (m/s).
    pub min_speed_m_s: f64,
    /// Normal tip speed above which a tap may be followed by a low bump (m/s).
    pub bump_min_speed_m_s: f64,
    /// Probability that a strong tap is followed by a low bump.
    pub bump_probability: f64,
    /// Level of the bump's force pulse relative to the tap's (dB).
    pub bump_level_db: Span,
}

impl Default for ContactSim {
    fn default() -> Self {
        Self {
            contact_time_ms: Span::new(2.5, 1.5, 4.0),
            rise_fraction: Span::new(0.35, 0.3, 0.5),
            loudness_exponent: Span::new(1.2, 1.0, 1.5),
            restitution: Span::new(0.1, 0.0, 0.3),
            backlash_deg: Span::new(1.0, 0.5, 2.0),
            min_speed_m_s: 0.02,
            bump_min_speed_m_s: 0.4,
            bump_probability: 0.6,
            bump_level_db: Span::new(-26.0, -32.0, -20.0),
        }
    }
}

/// The pad's modal resonator bank.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PadSim {
    /// The modes (12 to 16).
    pub modes: Vec<ModeSim>,
    /// Common factor on every mode frequency.
    pub freq_scale: Span,
    /// Relative spread of each mode's frequency around the common factor (fraction).
    pub freq_spread_frac: f64,
    /// Common factor on every T60.
    pub t60_scale: Span,
    /// Spread of each mode's level (dB, uniform ±).
    pub level_spread_db: f64,
    /// Factor on the decay rates while the fingertip rests on the pad.
    pub mute_factor: Span,
    /// Level of the attack noise relative to the modal peak (dB).
    pub attack_noise_db: Span,
    /// Peak of a nominal 0.6 m/s tap at nominal microphone gain (dBFS).
    pub reference_peak_dbfs: f64,
}

impl Default for PadSim {
    fn default() -> Self {
        let mode = |freq_hz, level_db, t60_ms| ModeSim {
            freq_hz,
            level_db,
            t60_ms,
        };
        Self {
            modes: vec![
                mode(35.0, -4.0, 180.0),
                mode(258.0, -2.0, 120.0),
                mode(305.0, -6.0, 100.0),
                mode(603.0, -3.0, 100.0),
                mode(768.0, 0.0, 95.0),
                mode(830.0, 0.0, 90.0),
                mode(983.0, 2.0, 60.0),
                mode(1077.0, 0.0, 55.0),
                mode(1378.0, -1.0, 50.0),
                mode(1570.0, -2.0, 45.0),
                mode(2150.0, -11.0, 40.0),
                mode(2500.0, -13.0, 35.0),
                mode(3160.0, -15.0, 30.0),
                mode(4000.0, -26.0, 28.0),
                mode(4800.0, -30.0, 25.0),
            ],
            freq_scale: Span::new(1.0, 0.88, 1.12),
            freq_spread_frac: 0.03,
            t60_scale: Span::new(1.0, 0.6, 1.8),
            level_spread_db: 4.0,
            mute_factor: Span::new(3.0, 2.0, 5.0),
            attack_noise_db: Span::new(-16.0, -20.0, -12.0),
            reference_peak_dbfs: -6.0,
        }
    }
}

/// The room between the pad and the microphone.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RoomSim {
    /// Delay of the table reflection after the direct sound (ms).
    pub reflection_delay_ms: Span,
    /// Gain of the table reflection.
    pub reflection_gain: Span,
    /// Reverberation time of the diffuse tail (s).
    pub rt60_s: Span,
    /// Energy of the diffuse tail relative to the direct sound (dB).
    pub tail_level_db: Span,
}

impl Default for RoomSim {
    fn default() -> Self {
        Self {
            reflection_delay_ms: Span::new(2.5, 1.0, 4.0),
            reflection_gain: Span::new(0.5, 0.3, 0.7),
            rt60_s: Span::new(0.4, 0.2, 0.6),
            tail_level_db: Span::new(-16.0, -20.0, -12.0),
        }
    }
}

/// The microphone, its recorder and the input latency.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MicSim {
    /// Recorder gain relative to nominal (dB).
    pub gain_db: Span,
    /// Spread of the gain per episode (dB, uniform ±).
    pub gain_episode_db: f64,
    /// Distance from the pad (m); level follows 1/r relative to 0.3 m.
    pub distance_m: Span,
    /// Spectral tilt of the capsule (dB per decade around 1 kHz).
    pub tilt_db_per_decade: Span,
    /// Corner of the ADC coupling high-pass (Hz).
    pub highpass_hz: f64,
    /// Corner of the recorder's optional LO-CUT filter (Hz); 0 turns it off.
    pub lo_cut_hz: f64,
    /// DC offset (full scale).
    pub dc_offset: Span,
    /// Applies the analog soft knee (tanh above -1 dBFS) before the hard clip.
    pub soft_knee: bool,
    /// Frames per delivered block.
    pub period_frames: u32,
    /// Input latency: capture instant to availability on the host (ms).
    pub latency_ms: Span,
    /// Standard deviation of the latency's jitter per episode (ms).
    pub latency_episode_ms: f64,
}

impl Default for MicSim {
    fn default() -> Self {
        Self {
            gain_db: Span::new(0.0, -8.0, 8.0),
            gain_episode_db: 0.5,
            distance_m: Span::new(0.3, 0.2, 0.5),
            tilt_db_per_decade: Span::new(0.0, -3.0, 3.0),
            highpass_hz: 20.0,
            lo_cut_hz: 0.0,
            dc_offset: Span::new(-1.0e-3, -2.0e-3, 2.0e-3),
            soft_knee: true,
            period_frames: 256,
            latency_ms: Span::new(15.0, 5.0, 30.0),
            latency_episode_ms: 1.0,
        }
    }
}

/// Background sound of the room.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AmbienceSim {
    /// Room floor level (dBFS RMS in 20 ms windows), mostly below 200 Hz.
    pub floor_dbfs: Span,
    /// Number of static tonal lines (rounded).
    pub static_lines: Span,
    /// Level of each static line (dBFS RMS).
    pub line_level_dbfs: Span,
    /// Probability per session of mains hum.
    pub hum_probability: f64,
    /// Level of the hum's fundamental (dBFS RMS).
    pub hum_level_dbfs: Span,
    /// Rate of external transients: door, voice, click, buzz (per second).
    pub transient_rate_per_s: Span,
}

impl Default for AmbienceSim {
    fn default() -> Self {
        Self {
            floor_dbfs: Span::new(-59.0, -68.0, -52.0),
            static_lines: Span::new(2.0, 0.0, 3.0),
            line_level_dbfs: Span::new(-72.0, -80.0, -60.0),
            hum_probability: 0.3,
            hum_level_dbfs: Span::new(-75.0, -85.0, -65.0),
            transient_rate_per_s: Span::new(0.1, 0.0, 0.3),
        }
    }
}

/// Noise of the finger's motor and gears.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MotorSim {
    /// Level at top speed (dBFS RMS at nominal gain).
    pub level_dbfs: Span,
    /// Exponent of level against speed.
    pub speed_exponent: Span,
    /// Fall of the rotor harmonics (dB per harmonic).
    pub harmonic_slope_db: f64,
    /// Motor pole pairs: the harmonic boosted by the electrical line (rounded, 1 to 4).
    pub pole_pairs: Span,
    /// Worm-wheel teeth: the gear-mesh line's order (rounded, 8 to 14).
    pub gear_teeth: Span,
    /// Friction hiss relative to the tonal sum (dB).
    pub hiss_db: f64,
    /// Click at starts, stops and reversals relative to the running level (dB).
    pub click_db: f64,
    /// Depth of the slow random amplitude modulation (dB).
    pub wobble_db: f64,
    /// Level of the hum of a motor pressing on the pad (dBFS RMS).
    pub press_hum_dbfs: f64,
}

impl Default for MotorSim {
    fn default() -> Self {
        Self {
            level_dbfs: Span::new(-48.0, -54.0, -42.0),
            speed_exponent: Span::new(1.5, 1.0, 2.0),
            harmonic_slope_db: -4.0,
            pole_pairs: Span::new(2.0, 1.0, 4.0),
            gear_teeth: Span::new(11.0, 8.0, 14.0),
            hiss_db: -6.0,
            click_db: 15.0,
            wobble_db: 2.0,
            press_hum_dbfs: -70.0,
        }
    }
}

/// Faults of the recording path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultSim {
    /// Rate of dropouts (xruns) per 1 s clip; each is a zero-filled gap, dropped samples or a
    /// repeated block with equal odds.
    pub dropout_per_clip: Span,
    /// Rate of single-sample CRC clicks per 1 s clip.
    pub crc_click_per_clip: f64,
}

impl Default for FaultSim {
    fn default() -> Self {
        Self {
            dropout_per_clip: Span::new(0.01, 0.0, 0.02),
            crc_click_per_clip: 1.0e-3,
        }
    }
}

/// The simulated world: finger, pad, room, microphone, noise and faults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimSettings {
    /// Varies the world when true: the per-episode draws (pad drift, dynamics, latency jitter,
    /// gain), and with [`Self::draw_rig`] the session's rig too; every span at its nominal
    /// value when false.
    pub randomize: bool,
    /// Draws the session's rig (finger, contact, pad, room, microphone, ambience, motor and
    /// fault rates) from the spans per seed, so each seed is another hand on another pad;
    /// false keeps the rig at its nominal values, one lab's calibrated set-up, while episodes
    /// still vary. Only with [`Self::randomize`].
    pub draw_rig: bool,
    /// Hears the reference WAV as a person's tap on the session's rig: its level moves by how
    /// much louder the session's pad, room and microphone make a human tap than the nominal
    /// world (where the bundled references were made), as a reference tapped on the rig's own
    /// pad and recorded on its microphone would. False compares with the WAV's own level, which
    /// a randomised pad or gain can put out of the finger's reach.
    pub reference_through_rig: bool,
    /// Recorder gain over the nominal rig's at which the reference WAV was recorded (dB): with
    /// `reference_through_rig` the simulated rig hears the reference moved by minus this. 0 for
    /// the bundled references (made at nominal gain); a hot recording session is positive.
    pub reference_gain_db: f64,
    /// Joint, controller, sensors and latencies.
    pub finger: FingerSim,
    /// Fingertip-pad impact.
    pub contact: ContactSim,
    /// Pad modes.
    pub pad: PadSim,
    /// Room acoustics.
    pub room: RoomSim,
    /// Microphone and recorder.
    pub mic: MicSim,
    /// Background sound.
    pub ambience: AmbienceSim,
    /// Motor noise.
    pub motor: MotorSim,
    /// Recorder faults.
    pub faults: FaultSim,
}

impl Default for SimSettings {
    /// A realistic world: the nominal rig, episodes varied, noise and faults on.
    fn default() -> Self {
        Self {
            randomize: true,
            draw_rig: false,
            reference_through_rig: true,
            reference_gain_db: 0.0,
            finger: FingerSim::default(),
            contact: ContactSim::default(),
            pad: PadSim::default(),
            room: RoomSim::default(),
            mic: MicSim::default(),
            ambience: AmbienceSim::default(),
            motor: MotorSim::default(),
            faults: FaultSim::default(),
        }
    }
}

impl SimSettings {
    /// The default world with a rig drawn per seed (domain randomisation of the session).
    pub fn drawn_rigs() -> Self {
        Self {
            draw_rig: true,
            ..Self::default()
        }
    }

    /// Whether the session's rig is drawn from the spans (`randomize` and `draw_rig`).
    pub fn draws_rig(&self) -> bool {
        self.randomize && self.draw_rig
    }

    /// The nominal, fault-free world: randomisation off, no transients, no mains hum, no
    /// dropouts or CRC clicks. Room floor, static lines and motor noise stay on.
    pub fn paper() -> Self {
        let mut settings = Self {
            randomize: false,
            ..Self::default()
        };
        settings.ambience.hum_probability = 0.0;
        settings.ambience.transient_rate_per_s = Span::fixed(0.0);
        settings.faults.dropout_per_clip = Span::fixed(0.0);
        settings.faults.crc_click_per_clip = 0.0;
        settings
    }

    /// Checks every value against its physical or documented range; errors name `sim.<key>`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_range("sim.reference_gain_db", self.reference_gain_db, -40.0, 40.0)?;
        self.validate_finger()?;
        self.validate_contact()?;
        self.validate_pad()?;
        self.validate_room_and_mic()?;
        self.validate_noise()
    }

    fn validate_finger(&self) -> Result<(), ConfigError> {
        let f = &self.finger;
        f.pad_angle_rad
            .validate("sim.finger.pad_angle_rad", 0.2, 1.0)?;
        check_range(
            "sim.finger.pad_drift_episode_rad",
            f.pad_drift_episode_rad,
            0.0,
            0.05,
        )?;
        check_range(
            "sim.finger.rest_angle_rad",
            f.rest_angle_rad,
            SAFE_ANGLE_MIN_RAD,
            0.4,
        )?;
        f.lever_scale.validate("sim.finger.lever_scale", 0.5, 1.5)?;
        f.align.validate("sim.finger.align", 0.1, 1.0)?;
        f.tau_p_ms.validate("sim.finger.tau_p_ms", 1.0, 500.0)?;
        f.tau_m_ms.validate("sim.finger.tau_m_ms", 0.5, 100.0)?;
        f.deadband_deg
            .validate("sim.finger.deadband_deg", 0.0, 5.0)?;
        f.max_speed_rad_s
            .validate("sim.finger.max_speed_rad_s", 0.5, 8.07)?;
        check_range(
            "sim.finger.dynamics_episode_frac",
            f.dynamics_episode_frac,
            0.0,
            0.3,
        )?;
        f.command_latency_ms
            .validate("sim.finger.command_latency_ms", 0.0, 20.0)?;
        f.feedback_latency_ms
            .validate("sim.finger.feedback_latency_ms", 0.0, 20.0)?;
        f.position_noise_deg
            .validate("sim.finger.position_noise_deg", 0.0, 2.0)?;
        check_range(
            "sim.finger.velocity_noise_rad_s",
            f.velocity_noise_rad_s,
            0.0,
            1.0,
        )?;
        f.stall_error_deg
            .validate("sim.finger.stall_error_deg", 0.5, 20.0)?;
        f.stall_time_ms
            .validate("sim.finger.stall_time_ms", 1.0, 200.0)?;
        check_range("sim.finger.indent_rad", f.indent_rad, 0.0, 0.05)
    }

    fn validate_contact(&self) -> Result<(), ConfigError> {
        let c = &self.contact;
        c.contact_time_ms
            .validate("sim.contact.contact_time_ms", 0.3, 9.0)?;
        c.rise_fraction
            .validate("sim.contact.rise_fraction", 0.1, 0.9)?;
        c.loudness_exponent
            .validate("sim.contact.loudness_exponent", 0.5, 2.0)?;
        c.restitution
            .validate("sim.contact.restitution", 0.0, 0.9)?;
        c.backlash_deg
            .validate("sim.contact.backlash_deg", 0.0, 5.0)?;
        check_range("sim.contact.min_speed_m_s", c.min_speed_m_s, 0.0, 0.5)?;
        check_range(
            "sim.contact.bump_min_speed_m_s",
            c.bump_min_speed_m_s,
            0.0,
            5.0,
        )?;
        check_range("sim.contact.bump_probability", c.bump_probability, 0.0, 1.0)?;
        c.bump_level_db
            .validate("sim.contact.bump_level_db", -60.0, 0.0)
    }

    fn validate_pad(&self) -> Result<(), ConfigError> {
        let p = &self.pad;
        check_range("sim.pad.modes.len", p.modes.len(), 12, 16)?;
        for (i, m) in p.modes.iter().enumerate() {
            check_range(
                &format!("sim.pad.modes[{i}].freq_hz"),
                m.freq_hz,
                20.0,
                8000.0,
            )?;
            check_range(
                &format!("sim.pad.modes[{i}].level_db"),
                m.level_db,
                -60.0,
                20.0,
            )?;
            check_range(&format!("sim.pad.modes[{i}].t60_ms"), m.t60_ms, 5.0, 2000.0)?;
        }
        p.freq_scale.validate("sim.pad.freq_scale", 0.5, 2.0)?;
        check_range("sim.pad.freq_spread_frac", p.freq_spread_frac, 0.0, 0.2)?;
        p.t60_scale.validate("sim.pad.t60_scale", 0.2, 5.0)?;
        check_range("sim.pad.level_spread_db", p.level_spread_db, 0.0, 12.0)?;
        p.mute_factor.validate("sim.pad.mute_factor", 1.0, 20.0)?;
        p.attack_noise_db
            .validate("sim.pad.attack_noise_db", -60.0, 0.0)?;
        check_range(
            "sim.pad.reference_peak_dbfs",
            p.reference_peak_dbfs,
            -40.0,
            0.0,
        )
    }

    fn validate_room_and_mic(&self) -> Result<(), ConfigError> {
        let r = &self.room;
        r.reflection_delay_ms
            .validate("sim.room.reflection_delay_ms", 0.1, 5.0)?;
        r.reflection_gain
            .validate("sim.room.reflection_gain", 0.0, 0.95)?;
        r.rt60_s.validate("sim.room.rt60_s", 0.05, 2.0)?;
        r.tail_level_db
            .validate("sim.room.tail_level_db", -60.0, 0.0)?;
        let m = &self.mic;
        m.gain_db.validate("sim.mic.gain_db", -30.0, 30.0)?;
        check_range("sim.mic.gain_episode_db", m.gain_episode_db, 0.0, 6.0)?;
        m.distance_m.validate("sim.mic.distance_m", 0.05, 3.0)?;
        m.tilt_db_per_decade
            .validate("sim.mic.tilt_db_per_decade", -12.0, 12.0)?;
        check_range("sim.mic.highpass_hz", m.highpass_hz, 1.0, 100.0)?;
        if m.lo_cut_hz != 0.0 {
            check_range("sim.mic.lo_cut_hz", m.lo_cut_hz, 40.0, 400.0)?;
        }
        m.dc_offset.validate("sim.mic.dc_offset", -0.05, 0.05)?;
        check_range("sim.mic.period_frames", m.period_frames, 16, 2048)?;
        m.latency_ms.validate("sim.mic.latency_ms", 0.0, 200.0)?;
        check_range(
            "sim.mic.latency_episode_ms",
            m.latency_episode_ms,
            0.0,
            10.0,
        )
    }

    fn validate_noise(&self) -> Result<(), ConfigError> {
        let a = &self.ambience;
        a.floor_dbfs
            .validate("sim.ambience.floor_dbfs", -120.0, -20.0)?;
        a.static_lines
            .validate("sim.ambience.static_lines", 0.0, 3.0)?;
        a.line_level_dbfs
            .validate("sim.ambience.line_level_dbfs", -120.0, -20.0)?;
        check_range("sim.ambience.hum_probability", a.hum_probability, 0.0, 1.0)?;
        a.hum_level_dbfs
            .validate("sim.ambience.hum_level_dbfs", -120.0, -20.0)?;
        a.transient_rate_per_s
            .validate("sim.ambience.transient_rate_per_s", 0.0, 10.0)?;
        let m = &self.motor;
        m.level_dbfs
            .validate("sim.motor.level_dbfs", -120.0, -10.0)?;
        m.speed_exponent
            .validate("sim.motor.speed_exponent", 0.5, 3.0)?;
        check_range(
            "sim.motor.harmonic_slope_db",
            m.harmonic_slope_db,
            -20.0,
            0.0,
        )?;
        m.pole_pairs.validate("sim.motor.pole_pairs", 1.0, 4.0)?;
        m.gear_teeth.validate("sim.motor.gear_teeth", 8.0, 14.0)?;
        check_range("sim.motor.hiss_db", m.hiss_db, -40.0, 10.0)?;
        check_range("sim.motor.click_db", m.click_db, -20.0, 30.0)?;
        check_range("sim.motor.wobble_db", m.wobble_db, 0.0, 6.0)?;
        check_range("sim.motor.press_hum_dbfs", m.press_hum_dbfs, -120.0, -30.0)?;
        let f = &self.faults;
        f.dropout_per_clip
            .validate("sim.faults.dropout_per_clip", 0.0, 1.0)?;
        check_range(
            "sim.faults.crc_click_per_clip",
            f.crc_click_per_clip,
            0.0,
            1.0,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_and_paper_presets_validate() {
        SimSettings::default().validate().unwrap();
        SimSettings::paper().validate().unwrap();
    }

    #[test]
    fn paper_preset_turns_randomisation_and_events_off() {
        let sut = SimSettings::paper();
        assert!(!sut.randomize);
        assert_eq!(sut.faults.dropout_per_clip.max, 0.0);
        assert_eq!(sut.ambience.hum_probability, 0.0);
    }

    #[test]
    fn nominal_outside_its_span_is_rejected_with_its_key() {
        let mut sut = SimSettings::default();
        sut.finger.tau_p_ms.nominal = 70.0;
        let err = sut.validate().unwrap_err();
        assert!(
            err.to_string().contains("sim.finger.tau_p_ms.nominal"),
            "{err}"
        );
    }

    #[test]
    fn speed_above_the_urdf_limit_is_rejected() {
        let mut sut = SimSettings::default();
        sut.finger.max_speed_rad_s.max = 9.0;
        let err = sut.validate().unwrap_err();
        assert!(
            err.to_string().contains("sim.finger.max_speed_rad_s.max"),
            "{err}"
        );
    }

    #[test]
    fn too_few_modes_are_rejected() {
        let mut sut = SimSettings::default();
        sut.pad.modes.truncate(5);
        let err = sut.validate().unwrap_err();
        assert!(err.to_string().contains("sim.pad.modes.len"), "{err}");
    }

    #[test]
    fn a_bad_mode_is_named_by_its_index() {
        let mut sut = SimSettings::default();
        if let Some(m) = sut.pad.modes.get_mut(3) {
            m.t60_ms = 0.0;
        }
        let err = sut.validate().unwrap_err();
        assert!(err.to_string().contains("sim.pad.modes[3].t60_ms"), "{err}");
    }

    #[test]
    fn a_lo_cut_in_the_audio_band_is_rejected() {
        let mut sut = SimSettings::default();
        sut.mic.lo_cut_hz = 10.0;
        assert!(sut.validate().is_err());
        sut.mic.lo_cut_hz = 0.0;
        assert!(sut.validate().is_ok());
    }

    #[test]
    fn settings_round_trip_through_toml_and_reject_unknown_keys() {
        let sut = SimSettings::default();
        let text = toml::to_string(&sut).unwrap();
        let back: SimSettings = toml::from_str(&text).unwrap();
        assert_eq!(back, sut);
        let bad = "randomize = true\nbogus = 1\n";
        assert!(toml::from_str::<SimSettings>(bad).is_err());
    }

    #[test]
    fn partial_toml_fills_the_rest_from_defaults() {
        let sut: SimSettings = toml::from_str("[finger]\nrest_angle_rad = 0.1\n").unwrap();
        assert_eq!(sut.finger.rest_angle_rad, 0.1);
        assert_eq!(sut.pad, PadSim::default());
    }
}
