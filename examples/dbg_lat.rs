use empower::transport::iceoryx2::Iceoryx2Transport;
use empower::transport::topics::{Qos, Topic};
use empower::transport::Transport;
use std::time::{Duration, Instant};
fn main() {
    let t = Iceoryx2Transport::new("lat").unwrap();
    let a = Topic { name: "/lat/a".into(), ros_type: "a/msg/B".into(), qos: Qos::STREAM };
    let b = Topic { name: "/lat/b".into(), ros_type: "a/msg/B".into(), qos: Qos::STREAM };
    let mut sub_a = t.subscriber(&a).unwrap();
    let mut pub_b = t.publisher(&b).unwrap();
    let h = std::thread::spawn(move || {
        let _ = sub_a.recv_timeout(Duration::from_millis(10));
        for _ in 0..200 {
            let m = sub_a.recv_timeout(Duration::from_secs(5)).unwrap().unwrap();
            pub_b.publish(&m).unwrap();
        }
    });
    let mut pub_a = t.publisher(&a).unwrap();
    let mut sub_b = t.subscriber(&b).unwrap();
    let _ = sub_b.recv_timeout(Duration::from_millis(50));
    std::thread::sleep(Duration::from_millis(100));
    let t0 = Instant::now();
    for i in 0..200u32 {
        pub_a.publish(&i.to_le_bytes()).unwrap();
        sub_b.recv_timeout(Duration::from_secs(5)).unwrap().unwrap();
    }
    println!("round trip {:.3} ms", t0.elapsed().as_secs_f64() * 1e3 / 200.0);
    h.join().unwrap();
}
