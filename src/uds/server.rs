//! The UDS server proper: one request in, at most one response out, no I/O.
//!
//! Why pure: every service, every negative response code and the session
//! and security timers are then unit tests and a fuzz target (time is an
//! argument, monotonic nanoseconds; the seed generator can be replaced),
//! and the transport ([`super::isotp`]) is only sockets. Allocation is
//! fine: this is the diagnostic thread, not the 1 kHz path.
//!
//! The order of the checks is ISO 14229-1's general server response
//! behaviour (its figure "general server response behaviour"): service
//! supported (NRC 0x11), in the active session (0x7F), the minimum length
//! of a service with a sub-function (0x13), sub-function supported (0x12),
//! in the active session (0x7E), its security (0x33), then the service's
//! own checks (length 0x13, sequence 0x24, conditions 0x22, range 0x31).
//! On functional addressing the server sends no NRC 0x11, 0x12, 0x31, 0x7E
//! or 0x7F (ISO 14229-1's rule for functionally addressed requests), and
//! with the suppressPosRspMsgIndicationBit (bit 7 of a sub-function) no
//! positive response; a negative response is always sent otherwise.

use super::routine::{self, RID_ACTUATOR_TEST};
use super::{did, Backend, Identity, LiveData};
use crate::diag::dtc::Dtc;
use crate::diag::memory::FaultMemory;
use std::sync::Arc;

/// How the request arrived.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Addressing {
    Physical,
    Functional,
}

/// The diagnostic session.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Session {
    Default,
    Extended,
}

/// Negative response codes (ISO 14229-1 annex A).
pub mod nrc {
    pub const GENERAL_REJECT: u8 = 0x10;
    pub const SERVICE_NOT_SUPPORTED: u8 = 0x11;
    pub const SUB_FUNCTION_NOT_SUPPORTED: u8 = 0x12;
    pub const INCORRECT_LENGTH: u8 = 0x13;
    pub const RESPONSE_TOO_LONG: u8 = 0x14;
    pub const CONDITIONS_NOT_CORRECT: u8 = 0x22;
    pub const REQUEST_SEQUENCE_ERROR: u8 = 0x24;
    pub const REQUEST_OUT_OF_RANGE: u8 = 0x31;
    pub const SECURITY_ACCESS_DENIED: u8 = 0x33;
    pub const INVALID_KEY: u8 = 0x35;
    pub const EXCEEDED_NUMBER_OF_ATTEMPTS: u8 = 0x36;
    pub const REQUIRED_TIME_DELAY_NOT_EXPIRED: u8 = 0x37;
    pub const SUB_FUNCTION_NOT_SUPPORTED_IN_ACTIVE_SESSION: u8 = 0x7E;
    pub const SERVICE_NOT_SUPPORTED_IN_ACTIVE_SESSION: u8 = 0x7F;

    /// Every NRC this server sends.
    pub const ALL: [u8; 14] = [
        GENERAL_REJECT,
        SERVICE_NOT_SUPPORTED,
        SUB_FUNCTION_NOT_SUPPORTED,
        INCORRECT_LENGTH,
        RESPONSE_TOO_LONG,
        CONDITIONS_NOT_CORRECT,
        REQUEST_SEQUENCE_ERROR,
        REQUEST_OUT_OF_RANGE,
        SECURITY_ACCESS_DENIED,
        INVALID_KEY,
        EXCEEDED_NUMBER_OF_ATTEMPTS,
        REQUIRED_TIME_DELAY_NOT_EXPIRED,
        SUB_FUNCTION_NOT_SUPPORTED_IN_ACTIVE_SESSION,
        SERVICE_NOT_SUPPORTED_IN_ACTIVE_SESSION,
    ];

    /// Not sent in answer to a functionally addressed request.
    pub fn suppressed_on_functional(code: u8) -> bool {
        matches!(
            code,
            SERVICE_NOT_SUPPORTED
                | SUB_FUNCTION_NOT_SUPPORTED
                | REQUEST_OUT_OF_RANGE
                | SUB_FUNCTION_NOT_SUPPORTED_IN_ACTIVE_SESSION
                | SERVICE_NOT_SUPPORTED_IN_ACTIVE_SESSION
        )
    }
}

/// Service identifiers.
pub mod sid {
    pub const DIAGNOSTIC_SESSION_CONTROL: u8 = 0x10;
    pub const ECU_RESET: u8 = 0x11;
    pub const CLEAR_DIAGNOSTIC_INFORMATION: u8 = 0x14;
    pub const READ_DTC_INFORMATION: u8 = 0x19;
    pub const READ_DATA_BY_IDENTIFIER: u8 = 0x22;
    pub const SECURITY_ACCESS: u8 = 0x27;
    pub const ROUTINE_CONTROL: u8 = 0x31;
    pub const TESTER_PRESENT: u8 = 0x3E;
    pub const CONTROL_DTC_SETTING: u8 = 0x85;
    pub const NEGATIVE_RESPONSE: u8 = 0x7F;
}

/// P2server_max in the session response (ms).
pub const P2_MS: u16 = 50;
/// P2*server_max in the session response (ms; sent in units of 10 ms).
pub const P2_STAR_MS: u16 = 5000;
/// S3server: ISO 14229-2's 5 s.
pub const DEFAULT_S3_MS: u32 = 5000;
/// Length of a SecurityAccess seed and key (the key is the whole CMAC).
pub const SEED_LEN: usize = 16;
/// Failed sendKey attempts that start the delay (the last one gets 0x36).
pub const MAX_KEY_ATTEMPTS: u8 = 3;
/// The delay after [`MAX_KEY_ATTEMPTS`] failed keys, during which
/// requestSeed gets NRC 0x37.
pub const SECURITY_DELAY_NS: u64 = 10_000_000_000;
/// The longest response (ISO-TP's classic limit).
pub const MAX_RESPONSE: usize = 4095;
/// DTCFormatIdentifier in 0x19 0x01: SAE_J2012-DA_DTCFormat_00 (ISO 15031-6
/// base code + failure-type byte, as `diag::dtc` numbers its DTCs).
pub const DTC_FORMAT: u8 = 0x00;
/// The freeze frame's DTCSnapshotRecordNumber.
pub const SNAPSHOT_RECORD: u8 = 0x01;

/// DTCExtDataRecordNumbers of 0x19 0x06, with their data lengths.
pub mod ext {
    /// Occurrence counter (u32 BE; 0 without a record).
    pub const OCCURRENCES: u8 = 0x01;
    /// Aging counter: clean operation cycles towards healing (u8).
    pub const AGING: u8 = 0x02;
    /// Debounce counter: failed reports towards confirmation (u8).
    pub const DEBOUNCE: u8 = 0x03;
    /// Operation cycle of the first failure (u32 BE; only with a record).
    pub const FIRST_FAILURE_CYCLE: u8 = 0x04;
    /// First failure, wall clock, ns since the epoch (u64 BE; only with a record).
    pub const FIRST_FAILURE_TIME: u8 = 0x05;
    /// Latest failure, same encoding (only with a record).
    pub const LAST_FAILURE_TIME: u8 = 0x06;
    pub const ALL: [u8; 6] = [
        OCCURRENCES,
        AGING,
        DEBOUNCE,
        FIRST_FAILURE_CYCLE,
        FIRST_FAILURE_TIME,
        LAST_FAILURE_TIME,
    ];
}

/// The server's settings.
#[derive(Clone, Copy, Debug)]
pub struct ServerOptions {
    /// S3server (ms): without a request for this long a non-default session
    /// ends.
    pub s3_timeout_ms: u32,
    /// The SecurityAccess secret; `None`: 0x27 is not supported (and what it
    /// guards is then refused with 0x33).
    pub security_key: Option<[u8; 16]>,
}

impl Default for ServerOptions {
    fn default() -> Self {
        ServerOptions {
            s3_timeout_ms: DEFAULT_S3_MS,
            security_key: None,
        }
    }
}

/// The key for `seed`: AES-128-CMAC(secret, seed), all 16 bytes. What a
/// tester computes (tests/uds does it with `cryptography`).
pub fn key_for(secret: &[u8; 16], seed: &[u8]) -> [u8; 16] {
    use cmac::{Cmac, Mac};
    let mut m = <Cmac<aes::Aes128> as Mac>::new_from_slice(secret).expect("16-byte key");
    m.update(seed);
    m.finalize().into_bytes().into()
}

/// The kernel's random bytes (getrandom(2)); false if it failed.
fn os_random(buf: &mut [u8]) -> bool {
    let mut done = 0;
    while done < buf.len() {
        // SAFETY: the pointer and length describe the unfilled tail of `buf`.
        let n = unsafe { libc::getrandom(buf[done..].as_mut_ptr().cast(), buf.len() - done, 0) };
        if n < 0 {
            if std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            return false;
        }
        done += n as usize;
    }
    true
}

type Rng = Box<dyn FnMut(&mut [u8]) -> bool + Send>;

/// The SecurityAccess state.
struct Security {
    unlocked: bool,
    /// The seed sent by the last requestSeed, valid for one sendKey.
    seed: Option<[u8; SEED_LEN]>,
    failed: u8,
    /// requestSeed refused until then (monotonic ns).
    delay_until: Option<u64>,
    /// The stored attempts had reached [`MAX_KEY_ATTEMPTS`] when the server
    /// started: the delay runs again from the first `tick`.
    delay_at_start: bool,
}

/// The UDS server.
pub struct Server {
    backend: Arc<dyn Backend>,
    opts: ServerOptions,
    session: Session,
    /// Time of the last request (for S3).
    last_request_ns: u64,
    security: Security,
    rng: Rng,
}

type Reply = Result<Option<Vec<u8>>, u8>;

fn positive(sid: u8, body: &[u8]) -> Vec<u8> {
    let mut v = Vec::with_capacity(1 + body.len());
    v.push(sid.wrapping_add(0x40));
    v.extend_from_slice(body);
    v
}

impl Server {
    /// A server in the default session, locked, with seeds from getrandom(2).
    pub fn new(backend: Arc<dyn Backend>, opts: ServerOptions) -> Server {
        Self::with_rng(backend, opts, Box::new(os_random))
    }

    /// [`Server::new`] with another seed source (tests).
    pub fn with_rng(backend: Arc<dyn Backend>, opts: ServerOptions, rng: Rng) -> Server {
        // The attempt counter lives with the fault memory, so that a
        // restart gives no fresh attempts (ISO 14229-1's delay timer after
        // a power-on once the attempts are used up).
        let mut failed = 0;
        backend.with_memory(&mut |m: &mut FaultMemory| {
            failed = m.security_failures();
            false
        });
        Server {
            backend,
            opts,
            session: Session::Default,
            last_request_ns: 0,
            security: Security {
                unlocked: false,
                seed: None,
                failed,
                delay_until: None,
                delay_at_start: failed >= MAX_KEY_ATTEMPTS,
            },
            rng,
        }
    }

    /// The active session.
    pub fn session(&self) -> Session {
        self.session
    }

    /// Whether SecurityAccess is unlocked.
    pub fn unlocked(&self) -> bool {
        self.security.unlocked
    }

    /// The S3 timer: a non-default session ends `s3_timeout_ms` after the
    /// last request. The transport calls this between requests.
    pub fn tick(&mut self, now_ns: u64) {
        if std::mem::take(&mut self.security.delay_at_start) {
            self.security.delay_until = Some(now_ns.saturating_add(SECURITY_DELAY_NS));
        }
        let s3 = u64::from(self.opts.s3_timeout_ms) * 1_000_000;
        if self.session != Session::Default && now_ns.saturating_sub(self.last_request_ns) >= s3 {
            self.enter_session(Session::Default);
        }
    }

    /// Leaving or entering a session locks security access and drops a
    /// pending seed; back in the default session the DTC setting is on
    /// again (ISO 14229-1: ControlDTCSetting lasts for the non-default
    /// session only).
    fn enter_session(&mut self, s: Session) {
        // The actuator test lasts for the session it was started in (and
        // needs the security access that a session change locks); a start
        // the loop has not taken yet is replaced by this, so it never runs.
        if self
            .backend
            .routine_status()
            .is_some_and(|(st, taken)| st.state == routine::State::Running || !taken)
        {
            self.backend.routine(routine::Command::SessionEnded);
        }
        self.session = s;
        self.security.unlocked = false;
        self.security.seed = None;
        if s == Session::Default {
            self.backend.with_memory(&mut |m: &mut FaultMemory| {
                m.set_dtc_setting(true);
                false
            });
        }
    }

    /// Answers `request` received at `now_ns` (monotonic). `None`: nothing
    /// is sent (suppressed positive response, a suppressed NRC on
    /// functional addressing, or an empty request).
    pub fn handle(
        &mut self,
        request: &[u8],
        addressing: Addressing,
        now_ns: u64,
    ) -> Option<Vec<u8>> {
        self.tick(now_ns);
        let &sid = request.first()?;
        self.last_request_ns = now_ns;
        match self.dispatch(sid, request, addressing, now_ns) {
            Ok(r) => r,
            Err(code) => {
                if addressing == Addressing::Functional && nrc::suppressed_on_functional(code) {
                    None
                } else {
                    Some(vec![sid::NEGATIVE_RESPONSE, sid, code])
                }
            }
        }
    }

    fn dispatch(&mut self, s: u8, req: &[u8], addressing: Addressing, now_ns: u64) -> Reply {
        use sid::*;
        match s {
            DIAGNOSTIC_SESSION_CONTROL => self.session_control(req),
            ECU_RESET => self.ecu_reset(req),
            CLEAR_DIAGNOSTIC_INFORMATION => self.clear(req),
            READ_DTC_INFORMATION => self.read_dtc(req),
            READ_DATA_BY_IDENTIFIER => self.read_data(req),
            SECURITY_ACCESS => self.security_access(req, now_ns),
            TESTER_PRESENT => self.tester_present(req),
            CONTROL_DTC_SETTING => self.control_dtc_setting(req),
            ROUTINE_CONTROL => self.routine_control(req, addressing),
            _ => Err(nrc::SERVICE_NOT_SUPPORTED),
        }
    }

    /// The sub-function byte without the suppress bit, and the bit; the
    /// minimum length of a service with a sub-function is 2.
    fn sub(req: &[u8]) -> Result<(u8, bool), u8> {
        let &b = req.get(1).ok_or(nrc::INCORRECT_LENGTH)?;
        Ok((b & 0x7F, b & 0x80 != 0))
    }

    fn reply(suppress: bool, v: Vec<u8>) -> Reply {
        Ok((!suppress).then_some(v))
    }

    fn session_control(&mut self, req: &[u8]) -> Reply {
        let (sf, suppress) = Self::sub(req)?;
        let target = match sf {
            0x01 => Session::Default,
            0x03 => Session::Extended,
            _ => return Err(nrc::SUB_FUNCTION_NOT_SUPPORTED),
        };
        if req.len() != 2 {
            return Err(nrc::INCORRECT_LENGTH);
        }
        self.enter_session(target);
        let [p2h, p2l] = P2_MS.to_be_bytes();
        let [p2sh, p2sl] = (P2_STAR_MS / 10).to_be_bytes();
        Self::reply(suppress, positive(req[0], &[sf, p2h, p2l, p2sh, p2sl]))
    }

    fn tester_present(&mut self, req: &[u8]) -> Reply {
        let (sf, suppress) = Self::sub(req)?;
        if sf != 0x00 {
            return Err(nrc::SUB_FUNCTION_NOT_SUPPORTED);
        }
        if req.len() != 2 {
            return Err(nrc::INCORRECT_LENGTH);
        }
        Self::reply(suppress, positive(req[0], &[sf]))
    }

    fn ecu_reset(&mut self, req: &[u8]) -> Reply {
        let (sf, suppress) = Self::sub(req)?;
        match sf {
            // hardReset: only in the extended session (a tester's
            // deliberate step); softReset in any. Both restart the service.
            0x01 if self.session != Session::Extended => {
                return Err(nrc::SUB_FUNCTION_NOT_SUPPORTED_IN_ACTIVE_SESSION)
            }
            0x01 | 0x03 => {}
            _ => return Err(nrc::SUB_FUNCTION_NOT_SUPPORTED),
        }
        if req.len() != 2 {
            return Err(nrc::INCORRECT_LENGTH);
        }
        if !self.backend.request_reset() {
            return Err(nrc::CONDITIONS_NOT_CORRECT);
        }
        Self::reply(suppress, positive(req[0], &[sf]))
    }

    fn clear(&mut self, req: &[u8]) -> Reply {
        if req.len() != 4 {
            return Err(nrc::INCORRECT_LENGTH);
        }
        let group = u32::from_be_bytes([0, req[1], req[2], req[3]]);
        let mut result = Ok(0);
        self.backend.with_memory(&mut |m: &mut FaultMemory| {
            result = m.clear(group);
            result.is_ok()
        });
        match result {
            Ok(_) => Ok(Some(positive(req[0], &[]))),
            Err(_) => Err(nrc::REQUEST_OUT_OF_RANGE),
        }
    }

    fn control_dtc_setting(&mut self, req: &[u8]) -> Reply {
        if self.session != Session::Extended {
            return Err(nrc::SERVICE_NOT_SUPPORTED_IN_ACTIVE_SESSION);
        }
        let (sf, suppress) = Self::sub(req)?;
        let on = match sf {
            0x01 => true,
            0x02 => false,
            _ => return Err(nrc::SUB_FUNCTION_NOT_SUPPORTED),
        };
        // Turning fault recording off on a brake ECU hides faults: it
        // needs security access.
        if !on && !self.security.unlocked {
            return Err(nrc::SECURITY_ACCESS_DENIED);
        }
        match req.len() {
            2 => {}
            // DTCSettingControlOptionRecord: only the group of all DTCs.
            5 if req[2..5] == [0xFF, 0xFF, 0xFF] => {}
            5 => return Err(nrc::REQUEST_OUT_OF_RANGE),
            _ => return Err(nrc::INCORRECT_LENGTH),
        }
        self.backend.with_memory(&mut |m: &mut FaultMemory| {
            m.set_dtc_setting(on);
            false
        });
        Self::reply(suppress, positive(req[0], &[sf]))
    }

    fn security_access(&mut self, req: &[u8], now_ns: u64) -> Reply {
        if self.session != Session::Extended {
            return Err(nrc::SERVICE_NOT_SUPPORTED_IN_ACTIVE_SESSION);
        }
        let Some(secret) = self.opts.security_key else {
            return Err(nrc::SERVICE_NOT_SUPPORTED);
        };
        let (sf, suppress) = Self::sub(req)?;
        if let Some(t) = self.security.delay_until {
            if now_ns < t {
                if sf == 0x01 || sf == 0x02 {
                    return Err(nrc::REQUIRED_TIME_DELAY_NOT_EXPIRED);
                }
            } else {
                self.security.delay_until = None;
                self.set_failed(0);
            }
        }
        match sf {
            0x01 => {
                if req.len() != 2 {
                    return Err(nrc::INCORRECT_LENGTH);
                }
                let mut seed = [0u8; SEED_LEN];
                if self.security.unlocked {
                    // Already unlocked: a seed of zeros (ISO 14229-1).
                    return Self::reply(suppress, positive(req[0], &[&[sf][..], &seed].concat()));
                }
                if !(self.rng)(&mut seed) {
                    return Err(nrc::CONDITIONS_NOT_CORRECT);
                }
                self.security.seed = Some(seed);
                Self::reply(suppress, positive(req[0], &[&[sf][..], &seed].concat()))
            }
            0x02 => {
                if req.len() != 2 + SEED_LEN {
                    return Err(nrc::INCORRECT_LENGTH);
                }
                let Some(seed) = self.security.seed.take() else {
                    return Err(nrc::REQUEST_SEQUENCE_ERROR);
                };
                let want = key_for(&secret, &seed);
                // Constant time: the comparison must not say how many bytes matched.
                let diff = want
                    .iter()
                    .zip(&req[2..])
                    .fold(0u8, |acc, (a, b)| acc | (a ^ b));
                if diff != 0 {
                    self.set_failed(self.security.failed.saturating_add(1));
                    if self.security.failed >= MAX_KEY_ATTEMPTS {
                        self.security.delay_until = Some(now_ns.saturating_add(SECURITY_DELAY_NS));
                        return Err(nrc::EXCEEDED_NUMBER_OF_ATTEMPTS);
                    }
                    return Err(nrc::INVALID_KEY);
                }
                self.set_failed(0);
                self.security.unlocked = true;
                Self::reply(suppress, positive(req[0], &[sf]))
            }
            _ => Err(nrc::SUB_FUNCTION_NOT_SUPPORTED),
        }
    }

    /// 0x31 RoutineControl: the actuator test [`RID_ACTUATOR_TEST`]
    /// (`uds::routine`), physically addressed only, in the extended session
    /// after SecurityAccess. startRoutine's option record is the wheel (0
    /// FL .. 3 RR); it is refused with 0x22 unless the loop's latest values
    /// say standstill with the pedal released (the loop checks again on
    /// every step and aborts on any change). requestRoutineResults' status
    /// record: state (0 idle, 1 running, 2 completed, 3 aborted), abort
    /// reason, wheel, pulses begun.
    fn routine_control(&mut self, req: &[u8], addressing: Addressing) -> Reply {
        if self.session != Session::Extended {
            return Err(nrc::SERVICE_NOT_SUPPORTED_IN_ACTIVE_SESSION);
        }
        let (sf, suppress) = Self::sub(req)?;
        if !(1..=3).contains(&sf) {
            return Err(nrc::SUB_FUNCTION_NOT_SUPPORTED);
        }
        if req.len() < 4 {
            return Err(nrc::INCORRECT_LENGTH);
        }
        let rid = u16::from_be_bytes([req[2], req[3]]);
        // An actuator test is meant for one ECU: not on functional requests.
        if rid != RID_ACTUATOR_TEST || addressing == Addressing::Functional {
            return Err(nrc::REQUEST_OUT_OF_RANGE);
        }
        if !self.security.unlocked {
            return Err(nrc::SECURITY_ACCESS_DENIED);
        }
        if req.len() != if sf == 0x01 { 5 } else { 4 } {
            return Err(nrc::INCORRECT_LENGTH);
        }
        let status = self.backend.routine_status();
        let running = status.is_some_and(|(s, _)| s.state == routine::State::Running)
            || status.is_some_and(|(_, taken)| !taken);
        let head = [sf, req[2], req[3]];
        match sf {
            0x01 => {
                let wheel = req[4];
                if wheel > 3 {
                    return Err(nrc::REQUEST_OUT_OF_RANGE);
                }
                if running {
                    return Err(nrc::REQUEST_SEQUENCE_ERROR);
                }
                if !routine_conditions(&self.backend.live())
                    || !self.backend.routine(routine::Command::Start { wheel })
                {
                    return Err(nrc::CONDITIONS_NOT_CORRECT);
                }
                Self::reply(suppress, positive(req[0], &head))
            }
            0x02 => {
                if !running {
                    return Err(nrc::REQUEST_SEQUENCE_ERROR);
                }
                self.backend.routine(routine::Command::Stop);
                Self::reply(suppress, positive(req[0], &head))
            }
            _ => {
                let Some((s, _)) =
                    status.filter(|(s, _)| running || s.state != routine::State::Idle)
                else {
                    return Err(nrc::REQUEST_SEQUENCE_ERROR);
                };
                let (state, reason) = match s.state {
                    // Not taken yet: as good as running.
                    _ if running => (routine::State::Running.code(), 0),
                    routine::State::Aborted(a) => (s.state.code(), a.code()),
                    st => (st.code(), 0),
                };
                let mut body = head.to_vec();
                body.extend_from_slice(&[state, reason, s.wheel, s.pulses]);
                Self::reply(suppress, positive(req[0], &body))
            }
        }
    }

    /// The attempt counter, kept in the fault memory (persisted on change).
    fn set_failed(&mut self, n: u8) {
        self.security.failed = n;
        self.backend
            .with_memory(&mut |m: &mut FaultMemory| m.set_security_failures(n));
    }

    fn read_data(&mut self, req: &[u8]) -> Reply {
        if req.len() < 3 || !(req.len() - 1).is_multiple_of(2) {
            return Err(nrc::INCORRECT_LENGTH);
        }
        let live: LiveData = self.backend.live();
        let identity: Identity = self.backend.identity();
        let mut out = vec![req[0] + 0x40];
        let mut any = false;
        for pair in req[1..].chunks_exact(2) {
            let id = u16::from_be_bytes([pair[0], pair[1]]);
            let at = out.len();
            out.extend_from_slice(pair);
            if did::put(&mut out, id, &live, &identity) {
                any = true;
            } else {
                // Unsupported DIDs are left out; none supported is 0x31.
                out.truncate(at);
            }
            if out.len() > MAX_RESPONSE {
                return Err(nrc::RESPONSE_TOO_LONG);
            }
        }
        if !any {
            return Err(nrc::REQUEST_OUT_OF_RANGE);
        }
        Ok(Some(out))
    }

    fn read_dtc(&mut self, req: &[u8]) -> Reply {
        let (sf, suppress) = Self::sub(req)?;
        // 0x19 has no use for the suppress bit: a report nobody receives.
        if suppress {
            return Err(nrc::SUB_FUNCTION_NOT_SUPPORTED);
        }
        let want_len = match sf {
            0x01 | 0x02 => 3,
            0x04 | 0x06 => 6,
            0x0A => 2,
            _ => return Err(nrc::SUB_FUNCTION_NOT_SUPPORTED),
        };
        if req.len() != want_len {
            return Err(nrc::INCORRECT_LENGTH);
        }
        let mut result: Reply = Err(nrc::GENERAL_REJECT);
        self.backend.with_memory(&mut |m: &mut FaultMemory| {
            result = read_dtc_from(m, req, sf);
            false
        });
        result
    }
}

/// The actuator test's conditions on the loop's latest values: every wheel
/// and the reference speed known and at standstill, the driver's pressure
/// known and below the pedal threshold, and the loop running (a mode
/// known). The rest (the bus, a hand-back) the loop checks as it starts.
fn routine_conditions(l: &LiveData) -> bool {
    let still = |v: f64| v.is_finite() && v.abs() <= routine::STANDSTILL_MPS;
    l.wheel_mps.iter().all(|&w| still(w))
        && still(l.v_ref_mps)
        && l.driver_bar.is_finite()
        && l.driver_bar < routine::RELEASED_BAR
        && l.mode != LiveData::MODE_UNKNOWN
}

fn put_dtc(out: &mut Vec<u8>, d: Dtc, status: u8) {
    out.extend_from_slice(&d.number().to_be_bytes()[1..]);
    out.push(status);
}

fn read_dtc_from(m: &FaultMemory, req: &[u8], sf: u8) -> Reply {
    let avail = m.status_availability_mask();
    let mut out = vec![req[0] + 0x40, sf];
    match sf {
        0x01 => {
            let n = m.count_by_status_mask(req[2]).min(usize::from(u16::MAX)) as u16;
            out.extend_from_slice(&[avail, DTC_FORMAT]);
            out.extend_from_slice(&n.to_be_bytes());
        }
        0x02 => {
            out.push(avail);
            for (d, s) in m.by_status_mask(req[2]) {
                put_dtc(&mut out, d, s);
            }
        }
        0x0A => {
            out.push(avail);
            for (d, s) in m.supported() {
                put_dtc(&mut out, d, s);
            }
        }
        0x04 | 0x06 => {
            let number = u32::from_be_bytes([0, req[2], req[3], req[4]]);
            let d = Dtc::from_number(number).ok_or(nrc::REQUEST_OUT_OF_RANGE)?;
            let rec_no = req[5];
            put_dtc(&mut out, d, m.status(d));
            let record = m.record(d);
            if sf == 0x04 {
                if rec_no != SNAPSHOT_RECORD && rec_no != 0xFF {
                    return Err(nrc::REQUEST_OUT_OF_RANGE);
                }
                if let Some(r) = record {
                    out.push(SNAPSHOT_RECORD);
                    out.push(did::SNAPSHOT_DIDS.len() as u8);
                    for id in did::SNAPSHOT_DIDS {
                        out.extend_from_slice(&id.to_be_bytes());
                        did::put_frame(&mut out, id, &r.freeze_frame);
                    }
                }
            } else {
                let wanted: Vec<u8> = match rec_no {
                    0xFF => ext::ALL.to_vec(),
                    n if ext::ALL.contains(&n) => vec![n],
                    _ => return Err(nrc::REQUEST_OUT_OF_RANGE),
                };
                for n in wanted {
                    let at = out.len();
                    out.push(n);
                    match (n, record) {
                        (ext::OCCURRENCES, r) => {
                            out.extend_from_slice(&r.map_or(0, |r| r.occurrences).to_be_bytes())
                        }
                        (ext::AGING, _) => out.push(m.aging_count(d)),
                        (ext::DEBOUNCE, _) => out.push(m.debounce_count(d)),
                        (ext::FIRST_FAILURE_CYCLE, Some(r)) => {
                            out.extend_from_slice(&r.first_failure_cycle.to_be_bytes())
                        }
                        (ext::FIRST_FAILURE_TIME, Some(r)) => {
                            out.extend_from_slice(&r.first_failure_unix_ns.to_be_bytes())
                        }
                        (ext::LAST_FAILURE_TIME, Some(r)) => {
                            out.extend_from_slice(&r.last_failure_unix_ns.to_be_bytes())
                        }
                        // A record's data without a record: left out.
                        _ => out.truncate(at),
                    }
                }
            }
        }
        _ => return Err(nrc::SUB_FUNCTION_NOT_SUPPORTED),
    }
    if out.len() > MAX_RESPONSE {
        return Err(nrc::RESPONSE_TOO_LONG);
    }
    Ok(Some(out))
}

#[cfg(test)]
mod tests;
