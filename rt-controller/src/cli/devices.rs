//! `rt-controller devices`: what can be plugged in. [`run`] prints the audio inputs (channel
//! counts, sample rates, formats, and how [`crate::audio::cpal_source::CpalMicrophone`] would
//! open each) and the serial ports (USB vendor/product ids, serial number, product name).

use std::io::Write;

use anyhow::Context;
use serialport::{SerialPortInfo, SerialPortType};

use crate::audio::cpal_source::{
    InputCapabilities, InputDeviceInfo, format_rate_ranges, list_input_devices,
};

/// Arguments of `devices` (none yet).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct DevicesArgs {}

/// Lists audio inputs and serial ports on `out`. A listing that fails is reported in its
/// section; the command itself fails only if `out` cannot be written.
pub fn run(_args: &DevicesArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    let audio = match list_input_devices() {
        Ok(devices) => format_audio_inputs(&devices),
        Err(e) => format!("Audio inputs: cannot list ({e:#})\n"),
    };
    let serial = match serialport::available_ports() {
        Ok(ports) => format_serial_ports(&ports),
        Err(e) => format!("Serial ports: cannot list ({e})\n"),
    };
    write!(out, "{audio}\n{serial}").context("writing the device list")?;
    Ok(())
}

/// Compact list of numbers: `1-4` for a contiguous run, `1, 2, 6` otherwise.
fn format_counts(values: &[u16]) -> String {
    match (values.first(), values.last()) {
        (Some(&first), Some(&last))
            if values.len() > 2 && usize::from(last - first) + 1 == values.len() =>
        {
            format!("{first}-{last}")
        }
        _ => values
            .iter()
            .map(u16::to_string)
            .collect::<Vec<_>>()
            .join(", "),
    }
}

fn format_capabilities(caps: &InputCapabilities) -> String {
    let opens = match &caps.capture {
        Ok(format) => format!(
            "opens as {} ch {} at 44100 Hz{}",
            format.channels,
            format.sample_format,
            if format.channels == 1 {
                ""
            } else {
                " (downmixed to mono)"
            }
        ),
        Err(reason) => format!("not usable: {reason}"),
    };
    format!(
        "      channels {}; rates {}; formats {}\n      {opens}\n",
        format_counts(&caps.channels),
        format_rate_ranges(&caps.rate_ranges_hz),
        caps.formats.join(", "),
    )
}

/// The "Audio inputs" section.
pub fn format_audio_inputs(devices: &[InputDeviceInfo]) -> String {
    let mut text = String::from("Audio inputs (* = default):\n");
    if devices.is_empty() {
        text.push_str("  none found\n");
    }
    for device in devices {
        let mark = if device.is_default { '*' } else { ' ' };
        text.push_str(&format!("  {mark} {}\n", device.label));
        match &device.capabilities {
            Ok(caps) => text.push_str(&format_capabilities(caps)),
            Err(reason) => text.push_str(&format!("      formats unreadable: {reason}\n")),
        }
    }
    text
}

/// The "Serial ports" section.
pub fn format_serial_ports(ports: &[SerialPortInfo]) -> String {
    let mut text = String::from("Serial ports:\n");
    if ports.is_empty() {
        text.push_str("  none found\n");
    }
    for port in ports {
        let kind = match &port.port_type {
            SerialPortType::UsbPort(usb) => {
                let mut line = format!("USB {:04x}:{:04x}", usb.vid, usb.pid);
                if let Some(serial) = &usb.serial_number {
                    line.push_str(&format!(" serial {serial}"));
                }
                if let Some(product) = &usb.product {
                    line.push_str(&format!(" \"{product}\""));
                }
                if let Some(maker) = &usb.manufacturer {
                    line.push_str(&format!(" ({maker})"));
                }
                line
            }
            SerialPortType::PciPort => "PCI".to_owned(),
            SerialPortType::BluetoothPort => "Bluetooth".to_owned(),
            SerialPortType::Unknown => "unknown type".to_owned(),
        };
        text.push_str(&format!("  {}  {kind}\n", port.port_name));
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::audio::cpal_source::CaptureFormat;
    use serialport::UsbPortInfo;

    #[test]
    fn counts_compress_contiguous_runs_only() {
        assert_eq!(format_counts(&[1, 2, 3, 4]), "1-4");
        assert_eq!(format_counts(&[1, 2]), "1, 2");
        assert_eq!(format_counts(&[1, 2, 6]), "1, 2, 6");
        assert_eq!(format_counts(&[]), "");
    }

    #[test]
    fn audio_section_shows_formats_and_the_chosen_capture() {
        let devices = [
            InputDeviceInfo {
                label: "H6 (alsa:hw:CARD=H6,DEV=0)".to_owned(),
                is_default: true,
                capabilities: Ok(InputCapabilities {
                    channels: vec![2],
                    rate_ranges_hz: vec![(44_100, 48_000), (96_000, 96_000)],
                    formats: vec!["i16".to_owned(), "i32".to_owned()],
                    capture: Ok(CaptureFormat {
                        channels: 2,
                        sample_format: cpal::SampleFormat::I16,
                        period_frames: Some(441),
                    }),
                }),
            },
            InputDeviceInfo {
                label: "null (alsa:null)".to_owned(),
                is_default: false,
                capabilities: Err("device busy".to_owned()),
            },
        ];
        let text = format_audio_inputs(&devices);
        assert!(text.contains("* H6 (alsa:hw:CARD=H6,DEV=0)"), "{text}");
        assert!(text.contains("channels 2; rates 44100-48000 Hz, 96000 Hz; formats i16, i32"));
        assert!(text.contains("opens as 2 ch i16 at 44100 Hz (downmixed to mono)"));
        assert!(text.contains("formats unreadable: device busy"));
    }

    #[test]
    fn serial_section_shows_usb_ids_serial_and_product() {
        let ports = [
            SerialPortInfo {
                port_name: "/dev/ttyUSB0".to_owned(),
                port_type: SerialPortType::UsbPort(UsbPortInfo {
                    vid: 0x0403,
                    pid: 0x6001,
                    serial_number: Some("A10K5Z".to_owned()),
                    manufacturer: Some("FTDI".to_owned()),
                    product: Some("FT232R USB UART".to_owned()),
                }),
            },
            SerialPortInfo {
                port_name: "/dev/ttyS0".to_owned(),
                port_type: SerialPortType::PciPort,
            },
        ];
        let text = format_serial_ports(&ports);
        assert!(
            text.contains("/dev/ttyUSB0  USB 0403:6001 serial A10K5Z \"FT232R USB UART\" (FTDI)")
        );
        assert!(text.contains("/dev/ttyS0  PCI"));
        assert_eq!(format_serial_ports(&[]), "Serial ports:\n  none found\n");
    }
}
