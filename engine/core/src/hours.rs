//! Opening hours (`[hours]`): outside them the installation idles dark — no input,
//! simulation, effects, output or drawing, the clock paused, a frame a second so the
//! watchdog and the health report go on — and it resumes on time where it stopped.
//! Local time of the machine (its time zone, as `date` shows it).

use bevy_ecs::prelude::*;
use chrono::{Datelike, Timelike};

use crate::scene::SectionReader;

/// The days of the week as `[hours] days` names them, Monday first.
pub const DAYS: [&str; 7] = ["mon", "tue", "wed", "thu", "fri", "sat", "sun"];

/// When the installation is open: periods of the day on some days of the week.
#[derive(Clone, Debug, PartialEq)]
pub struct OpeningHours {
    /// `(open, close)` in seconds after midnight; `close < open` runs past midnight.
    /// Empty: open all day.
    pub periods: Vec<(u32, u32)>,
    /// Open on these days (Monday first). A period past midnight belongs to the day it
    /// opens on.
    pub days: [bool; 7],
    /// Frames per second while closed.
    pub closed_fps: f64,
}

impl Default for OpeningHours {
    fn default() -> Self {
        OpeningHours {
            periods: Vec::new(),
            days: [true; 7],
            closed_fps: 1.0,
        }
    }
}

impl OpeningHours {
    /// Whether open on `weekday` (0 Monday) at `seconds` after midnight.
    pub fn is_open(&self, weekday: usize, seconds: u32) -> bool {
        let yesterday = (weekday + 6) % 7;
        if self.periods.is_empty() {
            return self.days[weekday % 7];
        }
        self.periods.iter().any(|&(open, close)| {
            if open <= close {
                self.days[weekday % 7] && open <= seconds && seconds < close
            } else {
                (self.days[weekday % 7] && seconds >= open)
                    || (self.days[yesterday] && seconds < close)
            }
        })
    }

    /// Whether open now, by the machine's local time.
    pub fn is_open_now(&self) -> bool {
        let now = chrono::Local::now();
        self.is_open(
            now.weekday().num_days_from_monday() as usize,
            now.num_seconds_from_midnight(),
        )
    }

    /// Always open (no `[hours]`).
    pub fn always(&self) -> bool {
        self.periods.is_empty() && self.days.iter().all(|&d| d)
    }

    /// Reads `[hours]`: `open` a list of `"HH:MM-HH:MM"` (seconds optional: `HH:MM:SS`),
    /// `days` a list of day names, `closed_fps`. Errors name the entry and what is wrong.
    pub fn read(r: &SectionReader) -> OpeningHours {
        let mut hours = OpeningHours {
            closed_fps: r.f64("closed_fps", 1.0, crate::scene::Bounds::between(0.1, 30.0)),
            ..Default::default()
        };
        for (i, p) in r.string_list("open").iter().enumerate() {
            match parse_period(&p.value) {
                Ok(period) => hours.periods.push(period),
                Err(e) => r.sink().error(
                    p.span,
                    &format!("{}[{i}]", r.field("open")),
                    format!("{:?}: {e}", p.value),
                ),
            }
        }
        if r.contains("days") {
            hours.days = [false; 7];
            for (i, d) in r.string_list("days").iter().enumerate() {
                match DAYS
                    .iter()
                    .position(|n| n.eq_ignore_ascii_case(d.value.trim()))
                {
                    Some(k) => hours.days[k] = true,
                    None => r.sink().error(
                        d.span,
                        &format!("{}[{i}]", r.field("days")),
                        format!(
                            "unknown day {:?}: expected one of {}",
                            d.value,
                            DAYS.join(", ")
                        ),
                    ),
                }
            }
        }
        hours
    }
}

/// `"HH:MM-HH:MM"` (or with `:SS`) as seconds after midnight; `24:00` is midnight at the
/// end of the day.
pub fn parse_period(text: &str) -> Result<(u32, u32), String> {
    let (a, b) = text
        .split_once('-')
        .ok_or("expected a period \"HH:MM-HH:MM\", e.g. \"10:00-18:00\"")?;
    let (open, close) = (parse_time(a.trim())?, parse_time(b.trim())?);
    if open == close {
        return Err("opens and closes at the same time".into());
    }
    Ok((open, close))
}

fn parse_time(text: &str) -> Result<u32, String> {
    let parts: Vec<&str> = text.split(':').collect();
    let bad = || format!("{text:?} is not a time of day HH:MM or HH:MM:SS (00:00 to 24:00)");
    if !(2..=3).contains(&parts.len()) || parts.iter().any(|p| p.len() != 2) {
        return Err(bad());
    }
    let num = |p: &str| p.parse::<u32>().map_err(|_| bad());
    let (h, m) = (num(parts[0])?, num(parts[1])?);
    let s = if parts.len() == 3 { num(parts[2])? } else { 0 };
    let t = h * 3600 + m * 60 + s;
    if m > 59 || s > 59 || t > 24 * 3600 {
        return Err(bad());
    }
    Ok(t)
}

/// Whether the scene is open this frame (updated as each frame begins).
#[derive(Resource, Debug)]
pub struct Opening {
    pub hours: OpeningHours,
    pub open: bool,
}

impl Opening {
    pub fn new(hours: OpeningHours) -> Self {
        let open = hours.always() || hours.is_open_now();
        if !open {
            tracing::info!("opening hours: closed now; idling dark until the next opening");
        }
        Opening { hours, open }
    }
}

/// The run condition of the phases: the scene is open.
pub fn scene_open(opening: Res<Opening>) -> bool {
    opening.open
}

pub(crate) fn update_opening(mut opening: ResMut<Opening>) {
    if opening.hours.always() {
        return;
    }
    let open = opening.hours.is_open_now();
    if open != opening.open {
        opening.open = open;
        if open {
            tracing::info!("opening hours: open; the scene goes on");
        } else {
            tracing::info!("opening hours: closed; idling dark until the next opening");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hours(periods: &[&str], days: &[usize]) -> OpeningHours {
        let mut d = [false; 7];
        days.iter().for_each(|&k| d[k] = true);
        OpeningHours {
            periods: periods.iter().map(|p| parse_period(p).unwrap()).collect(),
            days: d,
            closed_fps: 1.0,
        }
    }

    const H: u32 = 3600;

    #[test]
    fn a_day_period_is_open_from_its_opening_to_its_closing() {
        let h = hours(&["10:00-18:00"], &[0, 1, 2, 3, 4]);
        assert!(!h.is_open(0, 10 * H - 1));
        assert!(h.is_open(0, 10 * H));
        assert!(h.is_open(4, 18 * H - 1));
        assert!(!h.is_open(4, 18 * H));
        // Not on Saturday.
        assert!(!h.is_open(5, 12 * H));
    }

    #[test]
    fn a_period_past_midnight_belongs_to_the_day_it_opens_on() {
        let h = hours(&["20:00-02:00"], &[4]); // Friday night
        assert!(h.is_open(4, 23 * H));
        assert!(h.is_open(5, H)); // Saturday 01:00, Friday's night
        assert!(!h.is_open(5, 3 * H));
        assert!(!h.is_open(5, 21 * H));
        assert!(!h.is_open(4, H)); // Friday 01:00 is Thursday's night
    }

    #[test]
    fn several_periods_and_seconds() {
        let h = hours(&["10:00-12:30", "14:00:30-24:00"], &[0, 1, 2, 3, 4, 5, 6]);
        assert!(h.is_open(2, 12 * H + 29 * 60));
        assert!(!h.is_open(2, 13 * H));
        assert!(!h.is_open(2, 14 * H + 29));
        assert!(h.is_open(2, 14 * H + 30));
        assert!(h.is_open(2, 24 * H - 1));
    }

    #[test]
    fn bad_periods_say_what_is_wrong() {
        for (text, says) in [
            ("10-18", "not a time of day"),
            ("10:00", "expected a period"),
            ("25:00-26:00", "not a time of day"),
            ("10:60-11:00", "not a time of day"),
            ("10:00-10:00", "same time"),
        ] {
            let e = parse_period(text).unwrap_err();
            assert!(e.contains(says), "{text}: {e}");
        }
    }
}
