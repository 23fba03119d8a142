// Example controller loop: 125 Hz, sends the measured state, uses the forecast's
// reference point (the 20th predicted position) as the human reference of the CGT.
//   phri-intent serve --model model.pt --endpoint ipc:///tmp/phri-intent.ipc --backend onnx
//   ./phri_client ipc:///tmp/phri-intent.ipc
#include <chrono>
#include <cmath>
#include <iostream>
#include <thread>

#include "phri_client.hpp"

int main(int argc, char** argv) {
  const std::string endpoint = argc > 1 ? argv[1] : "tcp://127.0.0.1:5557";
  const int dof = 2;
  const double dt = 0.008;
  phri::Client client(endpoint, dof, /*timeout_ms=*/5);
  double x[2] = {0, 0}, xd[2] = {0.1, 0}, u_h[2] = {2, 0}, x_ref_r[2] = {0, 0};
  auto next = std::chrono::steady_clock::now();
  for (int i = 0; i < 1000; ++i) {
    const double t = i * dt;
    x[0] = 0.1 * t;                 // stand-ins for the robot's measurements
    x_ref_r[0] = 0.1 * t;
    try {
      phri::Forecast f = client.step(t, x, xd, u_h, x_ref_r);
      if (i % 125 == 0)
        std::cout << "t=" << t << " ref=(" << f.reference[0] << ", " << f.reference[1] << ")"
                  << (f.fallback ? " [fallback: " + f.reason + "]" : "") << "\n";
      // ... feed f.reference to the controller (eq. 8) ...
    } catch (const phri::ServerError& e) {
      std::cerr << e.what() << "\n";  // e.g. time order: the controller keeps its last ref
    }
    next += std::chrono::microseconds(8000);
    std::this_thread::sleep_until(next);
  }
  client.reset();
  return 0;
}
