// pin_bench - time Pinocchio's core algorithms on a URDF, as a speed reference for pbt.
//
//   pin_bench URDF_PATH [iterations=20000] [seed=42]
//
// Builds a fixed-base model from the URDF, draws a pool of random (q, v, a, tau)
// samples from a fixed seed, and times each algorithm in 5 batches of
// `iterations` calls (std::chrono::steady_clock). It reports the best batch as
// nanoseconds per call, as one JSON object on stdout:
//   {"nq":..,"nv":..,"fk_ns":..,"fk_frames_ns":..,"frame_jacobian_ns":..,
//    "rnea_ns":..,"aba_ns":..,"crba_ns":..,"checksum":..,"iterations":..,
//    "seed":..,"frame":"..","pinocchio":".."}
// "checksum" sums one output value of every call, so the compiler cannot drop
// the work; it is deterministic for a given URDF, seed and iteration count.
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/multibody.hpp>
#include <pinocchio/parsers/urdf.hpp>

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <limits>
#include <random>
#include <string>
#include <vector>

namespace {

constexpr int kBatches = 5;
constexpr std::size_t kPool = 16;  // distinct random samples, used in turn

// Best of kBatches batches of `iters` calls of f(i); returns ns per call.
template <typename F>
double best_ns(long iters, F &&f) {
  using clock = std::chrono::steady_clock;
  for (long i = 0; i < iters / 10 + 1; ++i) f(i);  // warm-up
  double best = std::numeric_limits<double>::infinity();
  for (int b = 0; b < kBatches; ++b) {
    const auto t0 = clock::now();
    for (long i = 0; i < iters; ++i) f(i);
    const auto t1 = clock::now();
    const double ns = std::chrono::duration<double, std::nano>(t1 - t0).count() / double(iters);
    if (ns < best) best = ns;
  }
  return best;
}

std::string json_escape(const std::string &s) {
  std::string o;
  for (char c : s) {
    if (c == '"' || c == '\\') { o += '\\'; o += c; }
    else if (static_cast<unsigned char>(c) < 0x20) { char buf[8]; std::snprintf(buf, sizeof buf, "\\u%04x", c); o += buf; }
    else o += c;
  }
  return o;
}

}  // namespace

int main(int argc, char **argv) {
  if (argc < 2 || argc > 4) {
    std::fprintf(stderr, "usage: %s URDF_PATH [iterations] [seed]\n", argv[0]);
    return 2;
  }
  const long iters = argc > 2 ? std::atol(argv[2]) : 20000;
  const unsigned long seed = argc > 3 ? std::strtoul(argv[3], nullptr, 10) : 42;
  if (iters <= 0) {
    std::fprintf(stderr, "iterations must be positive\n");
    return 2;
  }

  pinocchio::Model model;
  try {
    pinocchio::urdf::buildModel(argv[1], model);
  } catch (const std::exception &e) {
    std::fprintf(stderr, "cannot load %s: %s\n", argv[1], e.what());
    return 1;
  }
  if (model.nv == 0) {
    std::fprintf(stderr, "%s has no movable joint\n", argv[1]);
    return 1;
  }
  pinocchio::Data data(model);

  // The last link: the last BODY frame in the model.
  pinocchio::FrameIndex frame = 0;
  for (pinocchio::FrameIndex i = 0; i < model.frames.size(); ++i)
    if (model.frames[i].type == pinocchio::BODY) frame = i;

  // Random samples: q = integrate(neutral, dq) with dq in [-pi, pi] so any joint
  // type (also continuous or free) gets a valid configuration.
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> angle(-3.14159265358979, 3.14159265358979);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  const Eigen::VectorXd q0 = pinocchio::neutral(model);
  std::vector<Eigen::VectorXd> qs, vs, as, taus;
  for (std::size_t k = 0; k < kPool; ++k) {
    Eigen::VectorXd dq(model.nv), v(model.nv), a(model.nv), tau(model.nv);
    for (int j = 0; j < model.nv; ++j) {
      dq[j] = angle(rng);
      v[j] = unit(rng);
      a[j] = unit(rng);
      tau[j] = unit(rng);
    }
    qs.push_back(pinocchio::integrate(model, q0, dq));
    vs.push_back(v);
    as.push_back(a);
    taus.push_back(tau);
  }

  double checksum = 0.0;
  const int last = model.njoints - 1;
  pinocchio::Data::Matrix6x J = pinocchio::Data::Matrix6x::Zero(6, model.nv);

  const double fk = best_ns(iters, [&](long i) {
    pinocchio::forwardKinematics(model, data, qs[i % kPool]);
    checksum += data.oMi[last].translation()[0];
  });
  const double fk_frames = best_ns(iters, [&](long i) {
    pinocchio::forwardKinematics(model, data, qs[i % kPool]);
    pinocchio::updateFramePlacements(model, data);
    checksum += data.oMf[frame].translation()[1];
  });
  const double jac = best_ns(iters, [&](long i) {
    pinocchio::computeFrameJacobian(model, data, qs[i % kPool], frame,
                                    pinocchio::LOCAL_WORLD_ALIGNED, J);
    checksum += J(0, model.nv - 1);
  });
  const double rnea = best_ns(iters, [&](long i) {
    const std::size_t k = i % kPool;
    checksum += pinocchio::rnea(model, data, qs[k], vs[k], as[k])[0];
  });
  const double aba = best_ns(iters, [&](long i) {
    const std::size_t k = i % kPool;
    checksum += pinocchio::aba(model, data, qs[k], vs[k], taus[k])[0];
  });
  const double crba = best_ns(iters, [&](long i) {
    checksum += pinocchio::crba(model, data, qs[i % kPool])(0, model.nv - 1);
  });

  std::printf(
      "{\"nq\":%d,\"nv\":%d,\"fk_ns\":%.2f,\"fk_frames_ns\":%.2f,\"frame_jacobian_ns\":%.2f,"
      "\"rnea_ns\":%.2f,\"aba_ns\":%.2f,\"crba_ns\":%.2f,\"checksum\":%.17g,"
      "\"iterations\":%ld,\"seed\":%lu,\"frame\":\"%s\",\"pinocchio\":\"%s\"}\n",
      model.nq, model.nv, fk, fk_frames, jac, rnea, aba, crba, checksum, iters, seed,
      json_escape(model.frames[frame].name).c_str(), PINOCCHIO_VERSION);
  return 0;
}
