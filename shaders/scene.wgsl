// The 3-D viewport's scene: instanced spheres (markers, joints, head) and cylinders (bones, body
// segments) lit by a head-light, plus coloured line lists (grid, axes, camera frusta, rays).
// World units are millimetres, Z up. Colours arrive linear (converted from sRGB on the CPU).

struct Globals {
    clip_from_world: mat4x4<f32>,
    // xyz: eye position in the world.
    eye_position: vec4<f32>,
    // xyz: direction the light travels, in the world (normalised).
    light_direction: vec4<f32>,
};

@group(0) @binding(0) var<uniform> globals: Globals;

struct MeshVertex {
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
};

struct Shaded {
    @builtin(position) clip: vec4<f32>,
    @location(0) normal: vec3<f32>,
    @location(1) world: vec3<f32>,
    @location(2) colour: vec4<f32>,
};

struct SphereInstance {
    // xyz: centre (mm), w: radius (mm).
    @location(2) centre_radius: vec4<f32>,
    @location(3) colour: vec4<f32>,
};

@vertex
fn vs_sphere(mesh: MeshVertex, instance: SphereInstance) -> Shaded {
    let world = instance.centre_radius.xyz + mesh.position * instance.centre_radius.w;
    var out: Shaded;
    out.clip = globals.clip_from_world * vec4<f32>(world, 1.0);
    out.normal = mesh.normal;
    out.world = world;
    out.colour = instance.colour;
    return out;
}

struct CylinderInstance {
    // xyz: start of the axis (mm), w: radius (mm).
    @location(2) start_radius: vec4<f32>,
    // xyz: end of the axis (mm).
    @location(3) end: vec4<f32>,
    @location(4) colour: vec4<f32>,
};

// The unit mesh is a cylinder of radius 1 around +Z from z = 0 to z = 1.
@vertex
fn vs_cylinder(mesh: MeshVertex, instance: CylinderInstance) -> Shaded {
    let start = instance.start_radius.xyz;
    let axis = instance.end.xyz - start;
    let axis_length = max(length(axis), 1e-6);
    let z = axis / axis_length;
    // Any vector not parallel to the axis gives the cross-section's basis.
    var helper = vec3<f32>(1.0, 0.0, 0.0);
    if (abs(z.x) > 0.9) {
        helper = vec3<f32>(0.0, 1.0, 0.0);
    }
    let x = normalize(cross(helper, z));
    let y = cross(z, x);
    let radius = instance.start_radius.w;
    let world = start + (x * mesh.position.x + y * mesh.position.y) * radius + axis * mesh.position.z;
    var out: Shaded;
    out.clip = globals.clip_from_world * vec4<f32>(world, 1.0);
    out.normal = x * mesh.normal.x + y * mesh.normal.y + z * mesh.normal.z;
    out.world = world;
    out.colour = instance.colour;
    return out;
}

@fragment
fn fs_shaded(in: Shaded) -> @location(0) vec4<f32> {
    let n = normalize(in.normal);
    let to_eye = normalize(globals.eye_position.xyz - in.world);
    let diffuse = max(dot(n, -globals.light_direction.xyz), 0.0);
    let half_vector = normalize(to_eye - globals.light_direction.xyz);
    let specular = pow(max(dot(n, half_vector), 0.0), 40.0) * 0.35;
    // A rim term keeps silhouettes readable against the dark background.
    let rim = pow(1.0 - max(dot(n, to_eye), 0.0), 3.0) * 0.15;
    let lit = in.colour.rgb * (0.28 + 0.72 * diffuse) + vec3<f32>(specular + rim);
    return vec4<f32>(lit, in.colour.a);
}

struct LineVertex {
    @location(0) position: vec3<f32>,
    @location(1) colour: vec4<f32>,
};

struct Flat {
    @builtin(position) clip: vec4<f32>,
    @location(0) colour: vec4<f32>,
};

@vertex
fn vs_line(vertex: LineVertex) -> Flat {
    var out: Flat;
    out.clip = globals.clip_from_world * vec4<f32>(vertex.position, 1.0);
    out.colour = vertex.colour;
    return out;
}

@fragment
fn fs_line(in: Flat) -> @location(0) vec4<f32> {
    return in.colour;
}
