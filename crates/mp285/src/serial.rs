//! The real serial port: 9600 8N1, no flow control, a short read timeout
//! (the driver's polling slice), then the driver's opening sequence.
//!
//! The driver waits and stamps its wire events on the clock it is given:
//! the job's clock, so that the controller's records and every other
//! device's land on one time base in the log.

use std::time::Duration;

use clock::{Clock, SystemClock};
use serialport::{ClearBuffer, DataBits, FlowControl, Parity, SerialPort, StopBits};

use crate::driver::{Config, Driver};
use crate::error::Error;

/// The port's read timeout: how often the driver looks at the e-stop flag.
pub const READ_SLICE: Duration = Duration::from_millis(10);

/// A driver on a real serial port, on the clock `C`.
pub type SerialDriver<C = SystemClock> = Driver<Box<dyn SerialPort>, C>;

/// Opens `path` at `baud` (9600 for the MP-285) and runs the opening sequence
/// on `clock`: wait, flush, read status, set absolute mode.
pub fn open<C: Clock>(path: &str, baud: u32, cfg: Config, clock: C) -> Result<SerialDriver<C>, Error> {
    let port = serialport::new(path, baud)
        .data_bits(DataBits::Eight)
        .parity(Parity::None)
        .stop_bits(StopBits::One)
        .flow_control(FlowControl::None)
        .timeout(READ_SLICE)
        .open()
        .map_err(|source| Error::Open {
            port: path.to_string(),
            source,
        })?;
    // Bytes from before we opened (a half-finished reply, line noise) go first;
    // Driver::open drains again after its settling wait.
    port.clear(ClearBuffer::All).map_err(|source| Error::Open {
        port: path.to_string(),
        source,
    })?;
    Driver::open(port, clock, cfg)
}
