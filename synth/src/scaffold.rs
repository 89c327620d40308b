//! `exo-synth new`: a subject file from measurements. The wearer's body mass
//! and height (the world's shank and foot and the thigh's length follow
//! from them by Winter's tables, `exo_runtime::core::normative::Segments`),
//! the robot's `[robot]` and `[actuator]` tables from a robot file (written
//! by identification, or typed from the data sheets; a subject file's will
//! do), the gait demand as a speed class (its stride period scaled to the
//! wearer), and for everything else the paper's values or this project's
//! defaults, each with its source (`subject_template.toml`). The file is
//! parsed and validated as `build` would before it is returned.

use crate::params::Subject;
use exo_runtime::core::normative::{wearer_stride_period, SpeedClass};
use std::path::Path;

const TEMPLATE: &str = include_str!("subject_template.toml");

/// What a new subject is made from.
pub struct NewSubject<'a> {
    pub name: &'a str,
    pub mass_kg: f64,
    pub height_m: f64,
    pub speed_class: SpeedClass,
    /// The robot file's path (named in the file) and text.
    pub robot_path: &'a Path,
    pub robot_text: &'a str,
    /// The command that made it, written at the top.
    pub command: &'a str,
}

/// The speed class as the subject file spells it.
fn class_name(c: SpeedClass) -> &'static str {
    ["very_slow", "slow", "free", "fast", "very_fast"][c as usize]
}

/// The `[robot]` and `[actuator]` tables of the robot file, as TOML, and the
/// motor's permissible speed; an error names the file and the table.
fn robot_tables(path: &Path, text: &str) -> Result<(String, f64), String> {
    let file = path.display();
    let doc: toml::Table = text.parse().map_err(|e| format!("{file}: not TOML: {e}"))?;
    let mut out = String::new();
    for (name, what) in [("robot", "the robot's mechanics (Table I)"), ("actuator", "the motor and drive")] {
        let table = doc
            .get(name)
            .and_then(toml::Value::as_table)
            .ok_or_else(|| format!("{file}: no [{name}] table ({what}); a robot file has [robot] and [actuator]"))?;
        let body = toml::to_string(table).map_err(|e| format!("{file}: [{name}]: {e}"))?;
        out += &format!("[{name}]                        # from {file}\n{body}\n");
    }
    let speed = doc
        .get("actuator")
        .and_then(|a| a.get("motor_max_speed_rad_s"))
        .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
        .ok_or_else(|| format!("{file}: [actuator] has no motor_max_speed_rad_s (the motor's permissible speed, rad/s)"))?;
    Ok((out, speed))
}

/// A number as TOML writes it, with the digits that matter here.
fn number(x: f64, digits: usize) -> String {
    let s = format!("{x:.digits$}");
    let s = s.trim_end_matches('0');
    if s.ends_with('.') {
        format!("{s}0")
    } else {
        s.to_string()
    }
}

/// The subject file's text, validated; an error names the flag or the robot file's table.
pub fn subject_file(n: &NewSubject) -> Result<String, String> {
    let wearer = exo_runtime::core::settings::Wearer { mass_kg: n.mass_kg as f32, height_m: n.height_m as f32 };
    wearer.validate().map_err(|v| {
        let flag = if v.field.ends_with("mass_kg") { "--mass" } else { "--height" };
        format!("{flag}: {}", v.rule)
    })?;
    let (tables, motor_max_speed) = robot_tables(n.robot_path, n.robot_text)?;
    let class = class_name(n.speed_class);
    let text = TEMPLATE
        .replace("@COMMAND@", n.command)
        .replace("@ROBOT_TABLES@", &tables)
        .replace(
            "@ROBOT_NAME@",
            &n.robot_path.file_name().map_or_else(|| n.robot_path.display().to_string(), |f| f.to_string_lossy().into_owned()),
        )
        .replace("@ROBOT@", &n.robot_path.display().to_string())
        .replace("@NAME@", n.name)
        .replace("@MASS@", &number(n.mass_kg, 1))
        .replace("@HEIGHT@", &number(n.height_m, 3))
        .replace("@CLASS@", class)
        .replace("@STRIDE@", &number(wearer_stride_period(n.speed_class, n.height_m), 3))
        .replace("@MAX_MOTOR_VELOCITY@", &number(motor_max_speed.min(700.0), 1));
    Subject::parse(&text, Path::new(&format!("{}.toml", n.name))).map_err(|e| format!("the new subject file is refused: {e}"))?;
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn new_subject(robot: &str) -> Result<String, String> {
        subject_file(&NewSubject {
            name: "wearer-1",
            mass_kg: 72.0,
            height_m: 1.78,
            speed_class: SpeedClass::VerySlow,
            robot_path: Path::new("robot.toml"),
            robot_text: robot,
            command: "exo-synth new",
        })
    }

    fn paper_robot() -> String {
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../gains/paper-physical.toml")).unwrap()
    }

    #[test]
    fn the_new_file_carries_the_wearer_the_robot_and_the_scaled_stride() {
        let text = new_subject(&paper_robot()).unwrap();
        let s = Subject::parse(&text, Path::new("wearer-1.toml")).unwrap();
        let robot = Subject::parse(&paper_robot(), Path::new("paper-physical.toml")).unwrap();
        assert_eq!((s.wearer.mass_kg, s.wearer.height_m), (72.0, 1.78));
        assert_eq!((s.robot.j_r, s.robot.k_s, s.robot.n_r), (robot.robot.j_r, robot.robot.k_s, robot.robot.n_r));
        assert_eq!(s.actuator.torque_constant_nm_a, robot.actuator.torque_constant_nm_a);
        // Dynamic similarity: 1.4 s at 1.75 m is 1.4 sqrt(1.78 / 1.75) at 1.78 m.
        assert!((s.gait_demand.stride_s as f64 - 1.4 * (1.78f64 / 1.75).sqrt()).abs() < 1e-3, "{}", s.gait_demand.stride_s);
        assert!(text.contains("# from robot.toml") && !text.contains('@'), "every placeholder is filled");
    }

    #[test]
    fn a_bad_measurement_or_robot_file_is_refused_naming_what_is_wrong() {
        let mut n = NewSubject {
            name: "x",
            mass_kg: 300.0,
            height_m: 1.78,
            speed_class: SpeedClass::Free,
            robot_path: Path::new("robot.toml"),
            robot_text: "",
            command: "",
        };
        let robot = paper_robot();
        n.robot_text = &robot;
        assert!(subject_file(&n).unwrap_err().starts_with("--mass"));
        n.mass_kg = 72.0;
        n.height_m = 0.5;
        assert!(subject_file(&n).unwrap_err().starts_with("--height"));
        let e = new_subject("[robot]\nj_r = 0.4\n").unwrap_err();
        assert!(e.contains("robot.toml") && e.contains("no [actuator]"), "{e}");
        let e = new_subject("not = [toml").unwrap_err();
        assert!(e.contains("not TOML"), "{e}");
    }
}
