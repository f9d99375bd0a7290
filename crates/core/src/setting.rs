//! The one error of every configuration check in the libraries, and the two range checks
//! that most of those checks are made of.
//!
//! Every `validate` of a settings type (the LiDAR spec, the explorer, the planners, the
//! simulator's suites, the learners) returns [`InvalidSetting`]: a program that links the
//! libraries can tell a refused setting from any other failure by its type, and the message
//! names the key as it is written in the configuration file.

/// A setting refused by its check. The message starts with the key as it reads in the
/// configuration file (`planners.dwa.sim_time must be in [0.01, 30] (got 0)`); a section that
/// checks its parts puts its own key in front with [`InvalidSetting::within`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct InvalidSetting {
    message: String,
}

impl InvalidSetting {
    /// The problem, said in full (the key first).
    pub fn new(message: impl Into<String>) -> Self {
        InvalidSetting {
            message: message.into(),
        }
    }

    /// The message, as [`std::fmt::Display`] writes it.
    pub fn message(&self) -> &str {
        &self.message
    }

    /// The same problem with its key under `section`: `section.` and the message
    /// (`recording.generate.` + `v_max must be …`).
    pub fn within(self, section: &str) -> Self {
        InvalidSetting {
            message: format!("{section}.{}", self.message),
        }
    }
}

impl From<String> for InvalidSetting {
    fn from(message: String) -> Self {
        InvalidSetting { message }
    }
}

impl From<&str> for InvalidSetting {
    fn from(message: &str) -> Self {
        InvalidSetting::new(message)
    }
}

/// `Err` naming `name` unless `v` is a finite number in `[lo, hi]` (the configuration checks
/// of every planner use it, so that their messages read alike).
pub fn check_range(name: &str, v: f64, lo: f64, hi: f64) -> Result<(), InvalidSetting> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(InvalidSetting::new(format!(
            "{name} must be in [{lo}, {hi}] (got {v})"
        )))
    }
}

/// `Err` naming `name` unless `n` is in `lo ..= hi`.
pub fn check_count(name: &str, n: usize, lo: usize, hi: usize) -> Result<(), InvalidSetting> {
    if (lo..=hi).contains(&n) {
        Ok(())
    } else {
        Err(InvalidSetting::new(format!(
            "{name} must be in {lo} … {hi} (got {n})"
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_checks_refuse_what_lies_outside_and_name_the_key() {
        assert!(check_range("a.b", 1.0, 0.0, 1.0).is_ok());
        assert!(check_range("a.b", 0.0, 0.0, 1.0).is_ok());
        for bad in [-1e-9, 1.0 + 1e-9, f64::NAN, f64::INFINITY] {
            let e = check_range("a.b", bad, 0.0, 1.0).unwrap_err();
            assert!(e.message().starts_with("a.b must be in [0, 1]"), "{e}");
        }
        assert!(check_count("n", 3, 1, 3).is_ok());
        assert_eq!(
            check_count("n", 4, 1, 3).unwrap_err().to_string(),
            "n must be in 1 … 3 (got 4)"
        );
        assert!(check_count("n", 0, 1, 3).is_err());
    }

    #[test]
    fn a_section_puts_its_key_in_front() {
        let e = InvalidSetting::new("v_max must be positive").within("recording.generate");
        assert_eq!(e.to_string(), "recording.generate.v_max must be positive");
        let e: InvalidSetting = String::from("x").into();
        assert_eq!(e, InvalidSetting::new("x"));
    }
}
