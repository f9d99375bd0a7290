//! Hand-written decoders for the three message types a recording needs, in the two wire
//! formats of ROS: ROS 1 serialisation (bags, and MCAP files with `ros1` encoding) and CDR
//! (ROS 2; MCAP files with `cdr` encoding).
//!
//! Messages are parsed whole, field by field, and must end exactly where the data ends, so a
//! message of another type or a damaged one is an error rather than garbage. Both formats
//! decode into the project's one set of ROS 1 message types (`lflh-msgs`, which `lflh-ros`
//! publishes and logs): a ROS 2 header has no sequence number (0) and its stamp's `int32`
//! seconds must not be negative (ROS 1 time cannot be). The tests check the ROS 1 decoder
//! against `lflh-msgs`'s serialiser, whose layout ROS's own Python classes check.
//!
//! Layouts (ROS 2 differences in brackets):
//!
//! - `std_msgs/Header`: `uint32 seq` [absent], `time stamp` (ROS 1: `uint32 secs, uint32 nsecs`;
//!   ROS 2 `builtin_interfaces/Time`: `int32 sec, uint32 nanosec`), `string frame_id`;
//! - `nav_msgs/Odometry`: header, `string child_frame_id`, pose (`float64` position x, y, z and
//!   orientation x, y, z, w, then `float64[36]` covariance), twist (`float64` linear x, y, z
//!   and angular x, y, z, then `float64[36]` covariance);
//! - `geometry_msgs/Twist`: linear x, y, z, angular x, y, z (`float64`);
//! - `geometry_msgs/TwistStamped`: header, then a twist.
//!
//! ROS 1 is little-endian with no padding; strings are a `uint32` length and the bytes. CDR
//! starts with a 4-byte encapsulation header (byte order, version), aligns every primitive to
//! its size (at most 8 in XCDR1, 4 in XCDR2) counted from after that header, and writes a
//! string as a `uint32` length that includes a terminating NUL.

use lflh_msgs::{
    Covariance, Header, Odometry, Point, Pose, PoseWithCovariance, Quaternion, Time, Twist,
    TwistStamped, TwistWithCovariance, Vector3,
};
use std::fmt;

/// A message that does not decode.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodeError(pub String);

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

type R<T> = Result<T, DecodeError>;

/// The wire format of a message's bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// ROS 1 serialisation.
    Ros1,
    /// ROS 2's CDR, with its encapsulation header.
    Cdr,
}

/// The primitives both wire formats are made of.
trait Wire {
    fn header(&mut self) -> R<Header>;
    fn string(&mut self, field: &str) -> R<String>;
    fn f64(&mut self, field: &str) -> R<f64>;
    fn finish(self) -> R<()>;
}

struct Ros1<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Ros1<'a> {
    fn take(&mut self, n: usize, field: &str) -> R<&'a [u8]> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.buf.len());
        let end = end.ok_or_else(|| {
            DecodeError(format!(
                "the message ends at byte {} while reading `{field}` ({n} more bytes needed)",
                self.buf.len()
            ))
        })?;
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn u32(&mut self, field: &str) -> R<u32> {
        Ok(u32::from_le_bytes(self.take(4, field)?.try_into().unwrap()))
    }
}

impl Wire for Ros1<'_> {
    fn header(&mut self) -> R<Header> {
        let seq = self.u32("header.seq")?;
        let secs = self.u32("header.stamp.secs")?;
        let nsecs = self.u32("header.stamp.nsecs")?;
        let frame_id = self.string("header.frame_id")?;
        Ok(Header {
            seq,
            stamp: Time { secs, nsecs },
            frame_id,
        })
    }

    fn string(&mut self, field: &str) -> R<String> {
        let n = self.u32(field)? as usize;
        Ok(String::from_utf8_lossy(self.take(n, field)?).into_owned())
    }

    fn f64(&mut self, field: &str) -> R<f64> {
        Ok(f64::from_le_bytes(self.take(8, field)?.try_into().unwrap()))
    }

    fn finish(self) -> R<()> {
        match self.buf.len() - self.pos {
            0 => Ok(()),
            n => Err(DecodeError(format!(
                "{n} bytes left over after the last field (the message is longer than its type)"
            ))),
        }
    }
}

struct Cdr<'a> {
    /// The data after the encapsulation header: alignment counts from its start.
    buf: &'a [u8],
    pos: usize,
    little: bool,
    max_align: usize,
}

impl<'a> Cdr<'a> {
    fn new(bytes: &'a [u8]) -> R<Self> {
        if bytes.len() < 4 {
            return Err(DecodeError(format!(
                "{} bytes: too short for the CDR encapsulation header",
                bytes.len()
            )));
        }
        // Representation identifiers of the encapsulation header (DDS-XTypes 7.6.3.1.2).
        let (little, max_align) = match (bytes[0], bytes[1]) {
            (0, 0) => (false, 8), // CDR_BE
            (0, 1) => (true, 8),  // CDR_LE
            (0, 6) => (false, 4), // CDR2_BE
            (0, 7) => (true, 4),  // CDR2_LE
            (a, b) => {
                return Err(DecodeError(format!(
                    "unsupported CDR representation {a:#04x} {b:#04x} (plain CDR or XCDR2 \
                     expected; parameter lists and delimited encodings are not ROS messages)"
                )));
            }
        };
        Ok(Cdr {
            buf: &bytes[4..],
            pos: 0,
            little,
            max_align,
        })
    }

    fn take(&mut self, n: usize, align: usize, field: &str) -> R<&'a [u8]> {
        let a = align.min(self.max_align);
        let start = self.pos.div_ceil(a) * a;
        let end = start.checked_add(n).filter(|&e| e <= self.buf.len());
        let end = end.ok_or_else(|| {
            DecodeError(format!(
                "the message ends at byte {} while reading `{field}` ({n} bytes at byte {})",
                self.buf.len() + 4,
                start + 4
            ))
        })?;
        self.pos = end;
        Ok(&self.buf[start..end])
    }

    fn u32(&mut self, field: &str) -> R<u32> {
        let b: [u8; 4] = self.take(4, 4, field)?.try_into().unwrap();
        Ok(if self.little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        })
    }
}

impl Wire for Cdr<'_> {
    fn header(&mut self) -> R<Header> {
        let sec = self.u32("header.stamp.sec")? as i32;
        let nanosec = self.u32("header.stamp.nanosec")?;
        let frame_id = self.string("header.frame_id")?;
        let secs = u32::try_from(sec).map_err(|_| {
            DecodeError(format!(
                "`header.stamp.sec` is {sec}: a stamp before the epoch has no ROS 1 time"
            ))
        })?;
        Ok(Header {
            seq: 0,
            stamp: Time {
                secs,
                nsecs: nanosec,
            },
            frame_id,
        })
    }

    fn string(&mut self, field: &str) -> R<String> {
        let n = self.u32(field)? as usize;
        let b = self.take(n, 1, field)?;
        // The length counts the terminating NUL; some writers send 0 for an empty string.
        let b = match b.split_last() {
            Some((0, s)) => s,
            None => b,
            Some(_) => {
                return Err(DecodeError(format!(
                    "`{field}`: a CDR string must end with a NUL byte"
                )));
            }
        };
        Ok(String::from_utf8_lossy(b).into_owned())
    }

    fn f64(&mut self, field: &str) -> R<f64> {
        let b: [u8; 8] = self.take(8, 8, field)?.try_into().unwrap();
        Ok(if self.little {
            f64::from_le_bytes(b)
        } else {
            f64::from_be_bytes(b)
        })
    }

    fn finish(self) -> R<()> {
        // Serialisers may pad the payload to a multiple of 4 bytes.
        match self.buf.len() - self.pos {
            0..=3 => Ok(()),
            n => Err(DecodeError(format!(
                "{n} bytes left over after the last field (the message is longer than its type)"
            ))),
        }
    }
}

fn f64s<const N: usize>(w: &mut impl Wire, field: &str) -> R<[f64; N]> {
    let mut out = [0.0; N];
    for x in &mut out {
        *x = w.f64(field)?;
    }
    Ok(out)
}

fn vector3(w: &mut impl Wire, field: &str) -> R<Vector3> {
    let [x, y, z] = f64s::<3>(w, field)?;
    Ok(Vector3 { x, y, z })
}

fn twist_body(w: &mut impl Wire, linear: &str, angular: &str) -> R<Twist> {
    Ok(Twist {
        linear: vector3(w, linear)?,
        angular: vector3(w, angular)?,
    })
}

fn odometry(mut w: impl Wire) -> R<Odometry> {
    let header = w.header()?;
    let child_frame_id = w.string("child_frame_id")?;
    let [x, y, z] = f64s::<3>(&mut w, "pose.pose.position")?;
    let [qx, qy, qz, qw] = f64s::<4>(&mut w, "pose.pose.orientation")?;
    let pose_cov = f64s::<36>(&mut w, "pose.covariance")?;
    let twist = twist_body(&mut w, "twist.twist.linear", "twist.twist.angular")?;
    let twist_cov = f64s::<36>(&mut w, "twist.covariance")?;
    w.finish()?;
    Ok(Odometry {
        header,
        child_frame_id,
        pose: PoseWithCovariance {
            pose: Pose {
                position: Point { x, y, z },
                orientation: Quaternion {
                    x: qx,
                    y: qy,
                    z: qz,
                    w: qw,
                },
            },
            covariance: Covariance(pose_cov),
        },
        twist: TwistWithCovariance {
            twist,
            covariance: Covariance(twist_cov),
        },
    })
}

/// Decodes a `nav_msgs/Odometry`.
pub fn decode_odometry(enc: Encoding, bytes: &[u8]) -> Result<Odometry, DecodeError> {
    match enc {
        Encoding::Ros1 => odometry(Ros1 { buf: bytes, pos: 0 }),
        Encoding::Cdr => odometry(Cdr::new(bytes)?),
    }
}

fn twist(mut w: impl Wire) -> R<Twist> {
    let t = twist_body(&mut w, "linear", "angular")?;
    w.finish()?;
    Ok(t)
}

fn twist_stamped(mut w: impl Wire) -> R<TwistStamped> {
    let header = w.header()?;
    let twist = twist_body(&mut w, "twist.linear", "twist.angular")?;
    w.finish()?;
    Ok(TwistStamped { header, twist })
}

/// Decodes a `geometry_msgs/Twist`.
pub fn decode_twist(enc: Encoding, bytes: &[u8]) -> Result<Twist, DecodeError> {
    match enc {
        Encoding::Ros1 => twist(Ros1 { buf: bytes, pos: 0 }),
        Encoding::Cdr => twist(Cdr::new(bytes)?),
    }
}

/// Decodes a `geometry_msgs/TwistStamped`.
pub fn decode_twist_stamped(enc: Encoding, bytes: &[u8]) -> Result<TwistStamped, DecodeError> {
    match enc {
        Encoding::Ros1 => twist_stamped(Ros1 { buf: bytes, pos: 0 }),
        Encoding::Cdr => twist_stamped(Cdr::new(bytes)?),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tiny independent serialiser, written from the wire rules above.
    struct Out {
        b: Vec<u8>,
        cdr: bool,
        big: bool,
    }

    impl Out {
        fn new(cdr: bool, big: bool) -> Self {
            let b = if cdr {
                vec![0, if big { 0 } else { 1 }, 0, 0]
            } else {
                vec![]
            };
            Out { b, cdr, big }
        }
        fn align(&mut self, n: usize) {
            if self.cdr {
                while !(self.b.len() - 4).is_multiple_of(n) {
                    self.b.push(0);
                }
            }
        }
        fn u32(&mut self, v: u32) {
            self.align(4);
            if self.big {
                self.b.extend(v.to_be_bytes())
            } else {
                self.b.extend(v.to_le_bytes())
            }
        }
        fn f64(&mut self, v: f64) {
            self.align(8);
            if self.big {
                self.b.extend(v.to_be_bytes())
            } else {
                self.b.extend(v.to_le_bytes())
            }
        }
        fn string(&mut self, s: &str) {
            if self.cdr {
                self.u32(s.len() as u32 + 1);
                self.b.extend(s.as_bytes());
                self.b.push(0);
            } else {
                self.u32(s.len() as u32);
                self.b.extend(s.as_bytes());
            }
        }
        fn header(&mut self, sec: u32, nsec: u32, frame: &str) {
            if !self.cdr {
                self.u32(7); // seq
            }
            self.u32(sec);
            self.u32(nsec);
            self.string(frame);
        }
    }

    fn odom_bytes(cdr: bool, big: bool, frame: &str) -> Vec<u8> {
        let mut o = Out::new(cdr, big);
        o.header(1_700_000_000, 250_000_000, frame);
        o.string("base");
        for v in [1.0, 2.0, 3.0, 0.0, 0.0, 0.5f64.sin(), 0.5f64.cos()] {
            o.f64(v);
        }
        for k in 0..36 {
            o.f64(k as f64);
        }
        for v in [0.7, 0.1, 0.0, 0.0, 0.0, -0.3] {
            o.f64(v);
        }
        for k in 0..36 {
            o.f64(-(k as f64));
        }
        o.b
    }

    #[test]
    fn odometry_decodes_in_every_encoding() {
        // Frame ids of several lengths move the alignment of everything after them.
        for frame in ["", "o", "odom", "odometry"] {
            for (cdr, big) in [(false, false), (true, false), (true, true)] {
                let enc = if cdr { Encoding::Cdr } else { Encoding::Ros1 };
                let m = decode_odometry(enc, &odom_bytes(cdr, big, frame)).unwrap();
                assert_eq!(m.header.stamp.to_nanos(), 1_700_000_000_250_000_000);
                assert_eq!(m.header.seq, if cdr { 0 } else { 7 });
                assert_eq!(m.header.frame_id, frame);
                assert_eq!(m.child_frame_id, "base");
                let p = m.pose.pose.position;
                assert_eq!([p.x, p.y, p.z], [1.0, 2.0, 3.0]);
                let (l, a) = (m.twist.twist.linear, m.twist.twist.angular);
                assert_eq!(
                    [l.x, l.y, l.z, a.x, a.y, a.z],
                    [0.7, 0.1, 0.0, 0.0, 0.0, -0.3]
                );
                assert_eq!(m.pose.covariance.0[35], 35.0);
                assert_eq!(m.twist.covariance.0[35], -35.0);
                let yaw = m.pose.pose.orientation.unit_yaw().unwrap();
                assert!((yaw - 1.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn damaged_messages_are_errors() {
        let b = odom_bytes(false, false, "odom");
        let e = decode_odometry(Encoding::Ros1, &b[..b.len() - 1]).unwrap_err();
        assert!(e.0.contains("twist.covariance"), "{e}");
        let mut long = b.clone();
        long.extend([0; 8]);
        assert!(
            decode_odometry(Encoding::Ros1, &long)
                .unwrap_err()
                .0
                .contains("left over")
        );
        // A Twist is not an Odometry, and the other way round.
        let mut t = Out::new(false, false);
        for v in [1.0, 0.0, 0.0, 0.0, 0.0, 0.5] {
            t.f64(v);
        }
        assert!(decode_odometry(Encoding::Ros1, &t.b).is_err());
        assert!(decode_twist(Encoding::Ros1, &b).is_err());
        assert!(decode_twist_stamped(Encoding::Ros1, &t.b).is_err());
        let tw = decode_twist(Encoding::Ros1, &t.b).unwrap();
        assert_eq!((tw.linear.x, tw.angular.z), (1.0, 0.5));
        let e = decode_odometry(Encoding::Cdr, &[0, 2, 0, 0, 1, 2]).unwrap_err();
        assert!(e.0.contains("unsupported CDR representation"), "{e}");
    }

    #[test]
    fn twist_stamped_and_cdr_padding() {
        let mut o = Out::new(true, false);
        o.header(5, 6, "base_link");
        for v in [0.4, 0.0, 0.0, 0.0, 0.0, 0.2] {
            o.f64(v);
        }
        o.b.extend([0, 0]); // padding some serialisers add
        let m = decode_twist_stamped(Encoding::Cdr, &o.b).unwrap();
        assert_eq!(m.header.stamp.to_nanos(), 5_000_000_006);
        assert_eq!((m.twist.linear.x, m.twist.angular.z), (0.4, 0.2));
        // A ROS 2 stamp before the epoch has no ROS 1 time.
        let mut o = Out::new(true, false);
        o.header((-5i32) as u32, 0, "base_link");
        for v in [0.4, 0.0, 0.0, 0.0, 0.0, 0.2] {
            o.f64(v);
        }
        let e = decode_twist_stamped(Encoding::Cdr, &o.b).unwrap_err();
        assert!(e.0.contains("before the epoch"), "{e}");
    }

    /// The ROS 1 decoder against the one set of message types' own serialiser (whose
    /// layout `lflh-ros`'s tests check against ROS's Python classes): every field back.
    #[test]
    fn ros1_decoding_inverts_the_message_types_serialiser() {
        let mut odom = Odometry {
            header: Header {
                seq: 42,
                stamp: Time::from_nanos(1_700_000_123_456_789_000),
                frame_id: "odom".into(),
            },
            child_frame_id: "base_link".into(),
            ..Default::default()
        };
        odom.pose.pose.position = Point {
            x: 1.5,
            y: -2.25,
            z: 0.125,
        };
        odom.pose.pose.orientation = Quaternion::from_yaw(0.7);
        for k in 0..36 {
            odom.pose.covariance.0[k] = k as f64 * 0.5;
            odom.twist.covariance.0[k] = -(k as f64);
        }
        odom.twist.twist = Twist {
            linear: Vector3 {
                x: 0.9,
                y: 0.01,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: -0.4,
            },
        };
        let bytes = lflh_msgs::to_bytes(&odom);
        assert_eq!(decode_odometry(Encoding::Ros1, &bytes).unwrap(), odom);
        let stamped = TwistStamped {
            header: odom.header.clone(),
            twist: odom.twist.twist,
        };
        let bytes = lflh_msgs::to_bytes(&stamped);
        assert_eq!(
            decode_twist_stamped(Encoding::Ros1, &bytes).unwrap(),
            stamped
        );
        let bytes = lflh_msgs::to_bytes(&stamped.twist);
        assert_eq!(decode_twist(Encoding::Ros1, &bytes).unwrap(), stamped.twist);
    }

    #[test]
    fn yaw_of_quaternions() {
        for yaw in [-3.0, -1.0, 0.0, 0.4, 3.1] {
            let q = Quaternion::from_yaw(yaw);
            assert!((q.unit_yaw().unwrap() - yaw).abs() < 1e-12);
        }
        let zero = Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 0.0,
        };
        assert_eq!(zero.unit_yaw(), None);
    }
}
