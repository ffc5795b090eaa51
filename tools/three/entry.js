// What ccmc's viewer (ccmc/view/assets/viewer.js) uses of three.js: bundled as the global THREE.
export {
  AmbientLight, BoxGeometry, BufferAttribute, BufferGeometry, Color,
  ConeGeometry, CylinderGeometry, DirectionalLight, DoubleSide, EdgesGeometry, Group,
  Line, LineBasicMaterial, LineSegments, Matrix4, Mesh, MeshBasicMaterial,
  MeshLambertMaterial, PerspectiveCamera, PlaneGeometry, REVISION, Scene,
  SphereGeometry, TorusGeometry, Vector3, WebGLRenderer, WireframeGeometry,
} from 'three';
export { OrbitControls } from 'three/addons/controls/OrbitControls.js';
