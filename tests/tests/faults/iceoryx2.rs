//! Faults only the iceoryx2 transport has: a foreign process that tries to publish on a run's
//! services, and a second launch with the run id of a live run.

use dptco_tests::*;
use dptco_wire::message::{Done, EstimateHeader, WireTick};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use std::time::Duration;

/// Tries to add a publisher to a service of a live run, as a foreign process would; returns
/// iceoryx2's refusal.
fn foreign_publisher_refusal<P>(
    node: &Node<dptco_iox::Svc>,
    name: &str,
    open: impl Fn(&Node<dptco_iox::Svc>, &ServiceName) -> Result<P, Box<dyn std::fmt::Debug>>,
) -> String {
    let service = ServiceName::new(name).unwrap();
    let result = open(node, &service);
    match result {
        Ok(_) => panic!("a foreign publisher on {name} was accepted"),
        Err(e) => {
            let e = format!("{e:?}");
            eprintln!("foreign publisher on {name} refused: {e}");
            e
        }
    }
}

/// Opens a pub/sub service of single `T` values and tries to add a publisher to it.
fn single_value_publisher<T: std::fmt::Debug + ZeroCopySend>(
    node: &Node<dptco_iox::Svc>,
    service: &ServiceName,
) -> Result<Publisher<dptco_iox::Svc, T, ()>, Box<dyn std::fmt::Debug>> {
    node.service_builder(service)
        .publish_subscribe::<T>()
        .open()
        .expect("a foreign process may open the service")
        .publisher_builder()
        .create()
        .map_err(|e| Box::new(e) as Box<dyn std::fmt::Debug>)
}

/// A foreign process (here: this test, with the run's own iceoryx2 configuration) tries to
/// publish on agent 1's `varpi` service, on the clock and on the done service during a run:
/// each is refused, because each service admits exactly its own publishers; the refusal is
/// the foreign side's error, printed here. The run finishes with exactly the trajectories of
/// the same run alone.
#[test]
fn foreign_publishers_on_varpi_and_clock_are_refused_and_the_run_is_unaffected() {
    let _serial = serial();
    let quad = scenario("quadratic-ring6");
    let steps = ["--max-step", "0.01"];
    let alone = scratch("foreign-alone");
    let o = launch(&quad, &alone, &run_id("foreignalone"), &steps);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let out = scratch("foreign");
    let run = run_id("foreign");
    let _guard = RunGuard(run.clone());
    let mut launcher = Proc::spawn(launch_command(&quad, &out, &run, &steps));
    launcher.wait_for_rows(&out, 1, 100, LIMIT);
    {
        let config = dptco_iox::iceoryx_config(&run).unwrap();
        let node = NodeBuilder::new()
            .name(&NodeName::new("intruder").unwrap())
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<dptco_iox::Svc>()
            .unwrap();
        let varpi = foreign_publisher_refusal(&node, &format!("dptco/{run}/varpi/0"), |n, s| {
            let service = n
                .service_builder(s)
                .publish_subscribe::<[f64]>()
                .user_header::<EstimateHeader>()
                .open()
                .expect("a foreign process may open the service");
            service
                .publisher_builder()
                .initial_max_slice_len(2)
                .create()
                .map_err(|e| Box::new(e) as Box<dyn std::fmt::Debug>)
        });
        let clock = foreign_publisher_refusal(
            &node,
            &format!("dptco/{run}/clock"),
            single_value_publisher::<WireTick>,
        );
        let done = foreign_publisher_refusal(
            &node,
            &format!("dptco/{run}/done"),
            single_value_publisher::<Done>,
        );
        for e in [&varpi, &clock, &done] {
            assert!(e.contains("ExceedsMaxSupportedPublishers"), "{e}");
        }
    }
    assert!(
        launcher.wait_for(Duration::ZERO).is_none(),
        "the run ended before the intrusion: the test proves nothing"
    );
    let (status, stderr) = launcher.finish(LIMIT, "launcher");
    assert!(status.success(), "the run must be unaffected: {stderr}");
    assert_eq!(
        trajectories(&out),
        trajectories(&alone),
        "trajectories differ"
    );
    assert_eq!(summary(&out)["z_star"], summary(&alone)["z_star"]);
    assert_nothing_left(&run, "after the intrusion");
}

/// A second launch with the run id of a live run is refused, naming the live nodes, and
/// touches nothing of the live run, which finishes normally.
#[test]
fn a_second_launch_with_the_id_of_a_live_run_is_refused_and_the_live_run_is_unaffected() {
    let _serial = serial();
    let quad = scenario("quadratic-ring6");
    let steps = ["--max-step", "0.01"];
    let run = run_id("twice");
    let _guard = RunGuard(run.clone());
    let first = scratch("twice-first");
    let mut launcher = Proc::spawn(launch_command(&quad, &first, &run, &steps));
    launcher.wait_for_rows(&first, 1, 100, LIMIT);
    let second = scratch("twice-second");
    let o = launch(&quad, &second, &run, &steps);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "run \"{run}\" is still in use by live iceoryx2 nodes"
        )),
        "the refusal must say why: {stderr}"
    );
    assert!(
        !second.join("agent-1.csv").exists(),
        "no agent of the second run may start"
    );
    let (status, stderr) = launcher.finish(LIMIT, "first launcher");
    assert!(
        status.success(),
        "the live run must be unaffected: {stderr}"
    );
    let reference = scratch("twice-reference");
    simulate(&quad, &reference, &steps);
    assert_eq!(trajectories(&first), trajectories(&reference));
    assert_nothing_left(&run, "after both launches");
}
