// Wire format v1 of the phri-intent forecast server (see docs/runtime.md).
// Header-only; needs only cppzmq (zmq.hpp) and the C++17 standard library.
// All numbers little-endian (x86-64 / ARM64 native order); floats are IEEE float64.
#pragma once

#include <cstdint>
#include <cstring>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <zmq.hpp>

namespace phri {

constexpr std::uint8_t kVersion = 1;
enum MsgType : std::uint8_t {
  SAMPLE = 1, RESET = 2, INFO = 3, FORECAST = 0x81, OK = 0x82, INFO_REPLY = 0x83, ERROR = 0xFF
};

#pragma pack(push, 1)
struct Header {            // 16 bytes, struct format "<4sBBBBIHH"
  char magic[4];           // "PHRI"
  std::uint8_t version;    // kVersion
  std::uint8_t type;       // MsgType
  std::uint8_t dof;
  std::uint8_t flags;      // see the kFlag* constants below
  std::uint32_t seq;       // echoed by the server
  std::uint16_t n;         // SAMPLE: rows of ref_future (0 or N); FORECAST: N
  std::uint16_t code;      // ERROR: error code
};
#pragma pack(pop)
static_assert(sizeof(Header) == 16, "header must be 16 bytes");

// Header flags (docs/runtime.md). SAMPLE: kFlagEffort asks for the controller's effort.
// FORECAST: kFlagFallback = fallback forecast, kFlagEffort = carries the effort,
// kFlagEffortLimited = the server's guard scaled it to its bound, kFlagEffortSafe = it is
// the safe effort (the sample was rejected). ERROR with kFlagEffort: the safe effort
// (dof values) comes before the message.
constexpr std::uint8_t kFlagFallback = 0x01;
constexpr std::uint8_t kFlagEffort = 0x02;
constexpr std::uint8_t kFlagEffortLimited = 0x04;
constexpr std::uint8_t kFlagEffortSafe = 0x08;

struct Forecast {
  double t = 0, latency_s = 0;
  int n = 0, dof = 0;
  std::vector<double> horizon;    // n * dof, row by row (m)
  std::vector<double> reference;  // dof: the point for the CGT (m)
  bool fallback = false;
  std::string reason;
  std::vector<double> effort;     // dof values (N) when asked for (kFlagEffort), else empty
  bool effort_limited = false;    // the guard scaled it to its force or rate bound
  bool effort_safe = false;       // the safe effort (zero, reached at the rate bound)
};

class ServerError : public std::runtime_error {
 public:
  ServerError(int code, const std::string& msg, std::vector<double> effort = {})
      : std::runtime_error("phri server error " + std::to_string(code) + ": " + msg),
        code(code),
        effort(std::move(effort)) {}
  int code;
  std::vector<double> effort;  // the safe effort (N) when the sample asked for one
};

// A SAMPLE frame: header, then t, x[dof], xd[dof], u_h[dof], x_ref_r[dof] (no ref_future).
inline std::vector<std::uint8_t> encode_sample(std::uint32_t seq, int dof, double t,
                                               const double* x, const double* xd,
                                               const double* u_h, const double* x_ref_r,
                                               bool want_effort = false) {
  std::vector<std::uint8_t> buf(sizeof(Header) + 8 * (1 + 4 * dof));
  Header h{};
  std::memcpy(h.magic, "PHRI", 4);
  h.version = kVersion;
  h.type = SAMPLE;
  h.dof = static_cast<std::uint8_t>(dof);
  h.flags = want_effort ? kFlagEffort : 0;
  h.seq = seq;
  std::memcpy(buf.data(), &h, sizeof h);
  std::uint8_t* p = buf.data() + sizeof h;
  std::memcpy(p, &t, 8);
  p += 8;
  for (const double* a : {x, xd, u_h, x_ref_r}) {
    std::memcpy(p, a, 8 * dof);
    p += 8 * dof;
  }
  return buf;
}

class Client {
 public:
  // endpoint e.g. "ipc:///tmp/phri-intent.ipc" or "tcp://127.0.0.1:5557"
  Client(const std::string& endpoint, int dof, int timeout_ms = 5)
      : ctx_(1), sock_(ctx_, zmq::socket_type::req), dof_(dof) {
    sock_.set(zmq::sockopt::rcvtimeo, timeout_ms);
    sock_.set(zmq::sockopt::linger, 0);
    sock_.connect(endpoint);
  }

  // One control step: send the sample (arrays of dof values, SI units), get the forecast
  // (and, with want_effort, the effort of a server started with --controller).
  // Throws ServerError on an ERROR reply (with want_effort its `effort` is the safe effort
  // to apply), std::runtime_error on a timeout (then the socket must be recreated: a REQ
  // socket cannot send before it got its reply).
  Forecast step(double t, const double* x, const double* xd, const double* u_h,
                const double* x_ref_r, bool want_effort = false) {
    zmq::message_t reply =
        request(encode_sample(++seq_, dof_, t, x, xd, u_h, x_ref_r, want_effort));
    const Header* rh = check(reply, FORECAST);
    Forecast f;
    f.n = rh->n;
    f.dof = rh->dof;
    f.fallback = rh->flags & kFlagFallback;
    const bool has_effort = rh->flags & kFlagEffort;
    f.effort_limited = has_effort && (rh->flags & kFlagEffortLimited);
    f.effort_safe = has_effort && (rh->flags & kFlagEffortSafe);
    const std::size_t count = 2 + f.n * f.dof + f.dof + (has_effort ? f.dof : 0);
    if (reply.size() < sizeof(Header) + 8 * count) throw std::runtime_error("truncated FORECAST");
    std::vector<double> v(count);
    std::memcpy(v.data(), static_cast<const std::uint8_t*>(reply.data()) + sizeof(Header),
                8 * count);
    f.t = v[0];
    f.latency_s = v[1];
    const std::size_t end = 2 + f.n * f.dof + f.dof;
    f.horizon.assign(v.begin() + 2, v.begin() + 2 + f.n * f.dof);
    f.reference.assign(v.begin() + 2 + f.n * f.dof, v.begin() + end);
    f.effort.assign(v.begin() + end, v.end());
    const char* rest = static_cast<const char*>(reply.data()) + sizeof(Header) + 8 * count;
    f.reason.assign(rest, reply.size() - sizeof(Header) - 8 * count);
    return f;
  }

  // End the episode (the server resets its history and writes a recording).
  void reset() {
    std::vector<std::uint8_t> buf(sizeof(Header));
    Header h = header(RESET);
    std::memcpy(buf.data(), &h, sizeof h);
    zmq::message_t reply = request(buf);
    check(reply, OK);
  }

 private:
  Header header(std::uint8_t type) {
    Header h{};
    std::memcpy(h.magic, "PHRI", 4);
    h.version = kVersion;
    h.type = type;
    h.dof = static_cast<std::uint8_t>(dof_);
    h.seq = ++seq_;
    return h;
  }

  zmq::message_t request(const std::vector<std::uint8_t>& buf) {
    sock_.send(zmq::buffer(buf), zmq::send_flags::none);
    zmq::message_t reply;
    if (!sock_.recv(reply, zmq::recv_flags::none)) throw std::runtime_error("server timeout");
    return reply;
  }

  const Header* check(const zmq::message_t& reply, std::uint8_t want) {
    if (reply.size() < sizeof(Header)) throw std::runtime_error("reply shorter than header");
    const Header* h = static_cast<const Header*>(reply.data());
    if (std::memcmp(h->magic, "PHRI", 4) != 0 || h->version != kVersion)
      throw std::runtime_error("bad magic or protocol version");
    if (h->type == ERROR) {
      const char* body = static_cast<const char*>(reply.data()) + sizeof(Header);
      std::size_t skip = (h->flags & kFlagEffort) ? 8 * static_cast<std::size_t>(h->dof) : 0;
      if (reply.size() < sizeof(Header) + skip) throw std::runtime_error("truncated ERROR");
      std::vector<double> effort(skip / 8);
      if (skip) std::memcpy(effort.data(), body, skip);
      throw ServerError(h->code, std::string(body + skip, reply.size() - sizeof(Header) - skip),
                        std::move(effort));
    }
    if (h->type != want) throw std::runtime_error("unexpected reply type");
    return h;
  }

  zmq::context_t ctx_;
  zmq::socket_t sock_;
  int dof_;
  std::uint32_t seq_ = 0;
};

}  // namespace phri
