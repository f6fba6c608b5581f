//! The placement flags (`--placement`, `--scheduling`): `dptco-os`'s names, parsed and listed
//! in `--help` by clap.

use clap::builder::{PossibleValuesParser, TypedValueParser};
use dptco_os::placement::Placement;
use dptco_os::sched::Scheduling;

/// The parser of `--placement`: one of [`Placement::NAMES`].
pub fn placement_parser() -> impl TypedValueParser<Value = Placement> {
    PossibleValuesParser::new(Placement::NAMES)
        .map(|name| name.parse().expect("a name of Placement::NAMES"))
}

/// The parser of `--scheduling`: one of [`Scheduling::NAMES`].
pub fn scheduling_parser() -> impl TypedValueParser<Value = Scheduling> {
    PossibleValuesParser::new(Scheduling::NAMES)
        .map(|name| name.parse().expect("a name of Scheduling::NAMES"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Flags {
        #[arg(long, value_parser = placement_parser(), default_value_t = Placement::default())]
        placement: Placement,
        #[arg(long, value_parser = scheduling_parser(), default_value_t = Scheduling::default())]
        scheduling: Scheduling,
    }

    #[test]
    fn every_name_parses_and_others_are_refused() {
        for p in Placement::ALL {
            let f = Flags::try_parse_from(["x", "--placement", p.name()]).unwrap();
            assert_eq!(f.placement, p);
        }
        let f = Flags::try_parse_from(["x", "--scheduling", "normal"]).unwrap();
        assert_eq!(f.scheduling, Scheduling::Normal);
        let f = Flags::try_parse_from(["x"]).unwrap();
        assert_eq!(
            (f.placement, f.scheduling),
            (Placement::Auto, Scheduling::Batch)
        );
        let e = Flags::try_parse_from(["x", "--placement", "one_core"])
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("one-core") && e.contains("scheduler"), "{e}");
    }
}
