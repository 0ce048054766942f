use empower::transport::ros2::{Ros2Config, Ros2Transport};
use empower::transport::topics::{Qos, Topic};
use empower::transport::Transport;
use std::time::Duration;
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let lo = args.get(1).map(|s| s == "lo").unwrap_or(true);
    let two = args.get(2).map(|s| s == "two").unwrap_or(false);
    let cfg = Ros2Config { domain_id: 78, localhost_only: lo, node_name: "dbg".into(), node_namespace: "/".into() };
    let t1 = Ros2Transport::new(&cfg).unwrap();
    let t2 = if two { Some(Ros2Transport::new(&cfg).unwrap()) } else { None };
    let tp = Topic { name: "/dbg/x".into(), ros_type: "a/msg/B".into(), qos: Qos::STREAM };
    let mut sub = t2.as_ref().unwrap_or(&t1).subscriber(&tp).unwrap();
    let mut publ = t1.publisher(&tp).unwrap();
    std::thread::sleep(Duration::from_millis(2000));
    for i in 0u32..3 { println!("pub {:?}", publ.publish(&[0,1,0,0,i as u8])); }
    for _ in 0..3 { println!("recv {:?}", sub.recv_timeout(Duration::from_millis(1000))); }
}
