#include "metrology/calibration/closed_form.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <sstream>

#include <Eigen/Dense>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "metrology/calibration/rotation.hpp"

namespace pmd {

using calibration_detail::kRad2Deg;

namespace {

double rotation_angle_rad(const Eigen::Matrix3d& R) {
  return std::acos(std::clamp(0.5 * (R.trace() - 1.0), -1.0, 1.0));
}

std::string names_list(std::span<const std::string> names, const std::vector<std::size_t>& idx) {
  std::string s;
  for (std::size_t k = 0; k < idx.size(); ++k) s += (k ? ", " : "") + names[idx[k]];
  return s;
}

std::string fixed(double v, int prec = 3) {
  std::ostringstream os;
  os.precision(prec);
  os << std::fixed << v;
  return os.str();
}

}  // namespace

Expected<VirtualScreenEstimate> estimate_virtual_screen(const CameraModel& camera, const ScreenModel& screen,
                                                        const PoseObservations& pose, std::size_t max_points) {
  if (pose.size() < 6) return Error{ErrorCode::kDegenerate, pose.name, "fewer than 6 correspondences for PnP"};
  const std::size_t step = std::max<std::size_t>(1, (pose.size() + max_points - 1) / std::max<std::size_t>(max_points, 1));
  std::vector<cv::Point3d> obj;
  std::vector<cv::Point2d> img;
  for (std::size_t i = 0; i < pose.size(); i += step) {
    // The virtual screen is a mirror image: flipping v makes its pose a
    // proper rotation that PnP can return (R_vc = R_pnp diag(1, -1, 1)).
    obj.emplace_back(pose.uv[i].x() * screen.pitch_u_mm, -pose.uv[i].y() * screen.pitch_v_mm, 0.0);
    img.emplace_back(pose.pixel[i].x(), pose.pixel[i].y());
  }
  cv::Mat K(3, 3, CV_64F), dist(5, 1, CV_64F);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) K.at<double>(r, c) = camera.K(r, c);
  for (int k = 0; k < 5; ++k) dist.at<double>(k) = camera.dist[static_cast<std::size_t>(k)];
  cv::Mat rvec, tvec;
  try {
    if (!cv::solvePnP(obj, img, K, dist, rvec, tvec, false, cv::SOLVEPNP_IPPE))
      return Error{ErrorCode::kNumerical, pose.name, "PnP of the virtual screen failed"};
    cv::solvePnPRefineLM(obj, img, K, dist, rvec, tvec);
  } catch (const cv::Exception& e) {
    return Error{ErrorCode::kNumerical, pose.name, std::string("PnP of the virtual screen failed: ") + e.what()};
  }
  std::vector<cv::Point2d> proj;
  cv::projectPoints(obj, rvec, tvec, K, dist, proj);
  double ss = 0;
  for (std::size_t i = 0; i < img.size(); ++i) {
    const double dx = proj[i].x - img[i].x, dy = proj[i].y - img[i].y;
    ss += dx * dx + dy * dy;
  }
  cv::Mat Rm;
  cv::Rodrigues(rvec, Rm);
  Eigen::Matrix3d Rp;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) Rp(r, c) = Rm.at<double>(r, c);
  VirtualScreenEstimate out;
  out.pose.R_vc = Rp * Eigen::Vector3d(1, -1, 1).asDiagonal();
  out.pose.t_vc = Eigen::Vector3d(tvec.at<double>(0), tvec.at<double>(1), tvec.at<double>(2));
  out.rms_px = std::sqrt(ss / static_cast<double>(img.size()));
  out.points = img.size();
  if (!out.pose.R_vc.allFinite() || !out.pose.t_vc.allFinite() || !(out.pose.t_vc.z() > 0))
    return Error{ErrorCode::kNumerical, pose.name, "PnP gave a virtual screen behind the camera"};
  return out;
}

Expected<ClosedFormResult> closed_form_screen_pose(std::span<const VirtualScreen> vs, std::span<const std::string> names,
                                                   const ScreenModel& screen, const ClosedFormOptions& o) {
  const std::size_t K = vs.size();
  if (names.size() != K) return invalid("names", "one name per virtual screen");
  if (K < 3) {
    std::string who = K == 0 ? std::string("poses") : names[0];
    return Error{ErrorCode::kDegenerate, who,
                 "under-determined: " + std::to_string(K) +
                     " mirror pose(s); the screen pose needs at least 3 mirror poses with non-parallel normals "
                     "(with fewer, screen translation and mirror distance trade off, paper section 3, Fig. 3)"};
  }
  // Reference points: a 3 x 3 grid over the panel, and their mirror images.
  std::vector<Eigen::Vector3d> X;
  for (int j = 0; j < 3; ++j)
    for (int i = 0; i < 3; ++i)
      X.emplace_back(0.5 * i * (screen.width_px - 1) * screen.pitch_u_mm, 0.5 * j * (screen.height_px - 1) * screen.pitch_v_mm,
                     0.0);
  std::vector<std::vector<Eigen::Vector3d>> Cp(K);
  for (std::size_t k = 0; k < K; ++k)
    for (const Eigen::Vector3d& x : X) Cp[k].push_back(vs[k].R_vc * x + vs[k].t_vc);

  // Angles between normals from the virtual rotations: R_vi R_vj^T = H_i H_j
  // turns by twice the angle between n_i and n_j.
  const double min_angle = o.min_normal_angle_deg / kRad2Deg;
  Eigen::MatrixXd angle(K, K);
  ClosedFormResult out;
  out.min_pair_angle_deg = 180.0;
  for (std::size_t i = 0; i < K; ++i)
    for (std::size_t j = 0; j < K; ++j) {
      angle(i, j) = 0.5 * rotation_angle_rad(vs[i].R_vc * vs[j].R_vc.transpose());
      if (i < j) {
        out.min_pair_angle_deg = std::min(out.min_pair_angle_deg, angle(i, j) * kRad2Deg);
        out.max_pair_angle_deg = std::max(out.max_pair_angle_deg, angle(i, j) * kRad2Deg);
      }
    }
  std::vector<std::size_t> isolated;
  for (std::size_t i = 0; i < K; ++i) {
    int partners = 0;
    for (std::size_t j = 0; j < K; ++j)
      if (j != i && angle(i, j) >= min_angle) ++partners;
    if (partners < 2) isolated.push_back(i);
  }
  if (!isolated.empty())
    return Error{ErrorCode::kDegenerate, names_list(names, isolated),
                 "mirror normals nearly parallel (largest angle between any two poses " + fixed(out.max_pair_angle_deg) +
                     " deg; each pose needs two others tilted by >= " + fixed(o.min_normal_angle_deg, 1) +
                     " deg): the screen pose is not determined; tilt the mirror by a few degrees between poses, "
                     "about two different axes"};

  // m_ij: the direction orthogonal to every difference of mirror images.
  std::vector<std::vector<Eigen::Vector3d>> m(K, std::vector<Eigen::Vector3d>(K, Eigen::Vector3d::Zero()));
  for (std::size_t i = 0; i < K; ++i)
    for (std::size_t j = i + 1; j < K; ++j) {
      Eigen::Matrix3d M = Eigen::Matrix3d::Zero();
      for (std::size_t p = 0; p < X.size(); ++p) {
        const Eigen::Vector3d q = Cp[j][p] - Cp[i][p];
        M += q * q.transpose();
      }
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> es(M);
      m[i][j] = m[j][i] = es.eigenvectors().col(0);
    }
  std::vector<Eigen::Vector3d> n(K);
  std::vector<std::size_t> single_axis;
  for (std::size_t i = 0; i < K; ++i) {
    Eigen::MatrixXd S(static_cast<Eigen::Index>(K - 1), 3);
    Eigen::Index r = 0;
    for (std::size_t j = 0; j < K; ++j) {
      if (j == i) continue;
      const double w = angle(i, j) >= min_angle ? std::sin(angle(i, j)) : 0.0;
      S.row(r++) = w * m[i][j].transpose();
    }
    Eigen::JacobiSVD<Eigen::MatrixXd> svd(S, Eigen::ComputeFullV);
    const Eigen::VectorXd sv = svd.singularValues();
    if (sv.size() < 2 || !(sv(1) >= o.min_constraint_ratio * sv(0))) single_axis.push_back(i);
    n[i] = svd.matrixV().col(2);
  }
  if (!single_axis.empty())
    return Error{ErrorCode::kDegenerate, names_list(names, single_axis),
                 "the mirror normals lie (nearly) in one plane: the mirror was tilted about a single axis only, "
                 "which leaves the screen pose undetermined; tilt it about a second axis in at least one pose"};

  // Linear least squares for T, d_i and the first two columns of R:
  //   T + 2 d_i n_i + X1 r1 + X2 r2 = Cp - 2 n_i (n_i . Cp).
  const Eigen::Index nu = static_cast<Eigen::Index>(9 + K);
  const Eigen::Index rows = static_cast<Eigen::Index>(3 * K * X.size());
  Eigen::MatrixXd A = Eigen::MatrixXd::Zero(rows, nu);
  Eigen::VectorXd b(rows);
  Eigen::Index row = 0;
  for (std::size_t i = 0; i < K; ++i)
    for (std::size_t p = 0; p < X.size(); ++p, row += 3) {
      A.block<3, 3>(row, 0).setIdentity();
      A.block<3, 1>(row, static_cast<Eigen::Index>(3 + i)) = 2.0 * n[i];
      A.block<3, 3>(row, static_cast<Eigen::Index>(3 + K)) = X[p].x() * Eigen::Matrix3d::Identity();
      A.block<3, 3>(row, static_cast<Eigen::Index>(6 + K)) = X[p].y() * Eigen::Matrix3d::Identity();
      b.segment<3>(row) = Cp[i][p] - 2.0 * n[i] * n[i].dot(Cp[i][p]);
    }
  const Eigen::VectorXd x = A.colPivHouseholderQr().solve(b);
  Eigen::Matrix3d Q;
  Q.col(0) = x.segment<3>(static_cast<Eigen::Index>(3 + K));
  Q.col(1) = x.segment<3>(static_cast<Eigen::Index>(6 + K));
  Q.col(2) = Q.col(0).cross(Q.col(1));
  Eigen::JacobiSVD<Eigen::Matrix3d> svd(Q, Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d R = svd.matrixU() * svd.matrixV().transpose();
  if (R.determinant() < 0) {
    Eigen::Matrix3d U = svd.matrixU();
    U.col(2) *= -1;
    R = U * svd.matrixV().transpose();
  }
  // With R fixed, T and d again (linear, 3 + K unknowns).
  Eigen::MatrixXd A2 = Eigen::MatrixXd::Zero(rows, static_cast<Eigen::Index>(3 + K));
  Eigen::VectorXd b2(rows);
  row = 0;
  for (std::size_t i = 0; i < K; ++i)
    for (std::size_t p = 0; p < X.size(); ++p, row += 3) {
      A2.block<3, 3>(row, 0).setIdentity();
      A2.block<3, 1>(row, static_cast<Eigen::Index>(3 + i)) = 2.0 * n[i];
      b2.segment<3>(row) = Cp[i][p] - 2.0 * n[i] * n[i].dot(Cp[i][p]) - R * X[p];
    }
  const Eigen::VectorXd x2 = A2.colPivHouseholderQr().solve(b2);
  out.R_sc = R;
  out.t_sc = x2.head<3>();
  for (std::size_t i = 0; i < K; ++i) {
    MirrorPlane mp{n[i], x2(static_cast<Eigen::Index>(3 + i))};
    if (mp.distance_mm < 0) {
      mp.normal_c = -mp.normal_c;
      mp.distance_mm = -mp.distance_mm;
    }
    out.mirrors.push_back(mp);
  }
  if (!out.R_sc.allFinite() || !out.t_sc.allFinite())
    return Error{ErrorCode::kNumerical, "poses", "closed-form screen pose is not finite"};
  ScreenModel s = screen;
  s.R_sc = out.R_sc;
  s.t_sc = out.t_sc;
  for (std::size_t i = 0; i < K; ++i) {
    const VirtualScreen v = virtual_screen(s, out.mirrors[i]);
    out.consistency_deg = std::max(out.consistency_deg, rotation_angle_rad(v.R_vc * vs[i].R_vc.transpose()) * kRad2Deg);
    out.consistency_mm = std::max(out.consistency_mm, (v.t_vc - vs[i].t_vc).norm());
    if (!(out.mirrors[i].distance_mm > 0))
      return Error{ErrorCode::kDegenerate, names[i], "closed form puts the mirror through the camera centre"};
  }
  for (std::size_t i = 0; i < K; ++i)
    for (std::size_t j = i + 1; j < K; ++j)
      if (angle(i, j) < min_angle)
        out.warnings.push_back(names[i] + " and " + names[j] + ": mirror normals only " +
                               fixed(angle(i, j) * kRad2Deg) + " deg apart (this pair adds no orientation information)");
  return out;
}

}  // namespace pmd
